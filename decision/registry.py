"""Plugin discovery: entry points, or an explicit ``module:attribute``.

Groups: ``habitbench.experts`` (subclasses of :class:`decision.base.Expert`) and
``habitbench.meta_controllers`` (subclasses of :class:`decision.base.MetaController`). The
built-ins are declared in ``setup.cfg`` exactly as a third-party package declares its own.
"""

from __future__ import annotations

import importlib
import re
from importlib.metadata import entry_points

from decision.base import Expert, MetaController
from decision.errors import PluginNotFound

EXPERT_GROUP = "habitbench.experts"
META_GROUP = "habitbench.meta_controllers"
_KIND: dict[str, tuple[str, type]] = {
    EXPERT_GROUP: ("expert", Expert),
    META_GROUP: ("meta-controller", MetaController),
}


_FOUND: dict[str, dict[str, str]] = {}


def available(group: str, refresh: bool = False) -> dict[str, str]:
    """Registered names of a group, mapped to their ``module:attribute``.

    Scanning the installed distributions costs tens of milliseconds, once per run of a
    protocol of hundreds: the scan is kept per process, and redone (``refresh``) before a
    name is declared unknown, so a plugin installed meanwhile is still found.
    """
    if refresh or group not in _FOUND:
        found: dict[str, str] = {}
        for ep in entry_points(group=group):
            found.setdefault(ep.name, ep.value)  # the first registration wins
        _FOUND[group] = found
    return dict(_FOUND[group])


def register_kind(group: str, kind: str, base: type) -> None:
    """Declare another plugin group (e.g. the tasks'), loaded like experts: by entry point
    or ``module:attribute``, checked to subclass ``base``."""
    _KIND[group] = (kind, base)


#: ``module:attribute``: dotted Python names on both sides (no relative imports, no blanks)
_TARGET = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*")


def _import(target: str, kind: str) -> type:
    if not _TARGET.fullmatch(target):
        raise PluginNotFound(
            f"cannot load {kind} {target!r}: give a registered name or module:attribute "
            "(dotted Python names, e.g. my_pkg.plugins:MyExpert)"
        )
    module_name, _, attr = target.partition(":")
    try:
        obj = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise PluginNotFound(f"cannot load {kind} {target!r}: {exc}") from None
    except (Exception, SystemExit) as exc:  # the plugin module's own code failed on import
        raise PluginNotFound(
            f"cannot load {kind} {target!r}: importing it raised {type(exc).__name__}: {exc}"
        ) from None
    return obj  # type: ignore[return-value]


def load(group: str, name: str) -> type:
    """The plugin class registered as ``name`` in ``group``, or named by ``module:attr``."""
    kind, base = _KIND[group]
    if ":" in name:
        cls = _import(name, kind)
    else:
        target = available(group).get(name) or available(group, refresh=True).get(name)
        if target is None:
            names = sorted(available(group))
            hint = ", ".join(names) if names else "none (is habitbench installed? pip install -e .)"
            raise PluginNotFound(f"unknown {kind} {name!r}; registered: {hint}")
        cls = _import(target, kind)
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise PluginNotFound(
            f"{kind} {name!r} is not a subclass of {base.__module__}.{base.__name__}"
        )
    return cls


def load_expert(name: str) -> type[Expert]:
    return load(EXPERT_GROUP, name)


def load_meta_controller(name: str) -> type[MetaController]:
    return load(META_GROUP, name)
