"""A controller resolved once: its meta-controller, the expert filling each role, and every
component's parameters, loaded by name and validated in one place.

Why one place: a controller's name, its role swaps (``roles.mf=kalman``) and its parameters
(``mf.alpha=0.1``, ``meta.beta=20``, a bare ``alpha``) are checked here, once, and the
result (classes and built ``Params``) is what :meth:`decision.layer.DecisionLayer.build`
constructs the layer from: nothing is loaded or validated a second time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from decision.base import Expert, MetaController, build_params
from decision.errors import ParameterError
from decision.registry import load_expert, load_meta_controller


@dataclass(frozen=True)
class Role:
    """One role of a controller: the expert plugin that fills it and its built parameters."""

    expert: str
    cls: type[Expert]
    params: Any


@dataclass(frozen=True)
class Controller:
    """A meta-controller and its experts, every parameter validated (frozen ``Params``, so
    one resolution may build any number of layers)."""

    name: str
    meta_cls: type[MetaController]
    meta_params: Any
    roles: Mapping[str, Role]

    @classmethod
    def resolve(
        cls, name: str, assignments: Mapping[str, Any], others: Iterable[str] = ()
    ) -> Controller:
        """Load ``name`` and validate ``assignments`` (flat keys, as ``--set`` gives them).

        Keys: ``<role>.<param>``, ``meta.<param>``, ``roles.<role>=<expert>``, or a bare
        ``<param>`` (every expert that has it, else the meta-controller). ``others``: the
        components the caller handles itself (e.g. ``task``), named in the messages only.

        Raises:
            PluginNotFound: no meta-controller or expert of that name.
            ParameterError: an unknown role or component, or a parameter that is unknown,
                of the wrong type or out of range.
        """
        others = tuple(others)
        meta_cls = load_meta_controller(name)
        roles = dict(meta_cls.roles)
        for key, value in assignments.items():
            if key.startswith("roles."):
                role = key.split(".", 1)[1]
                if role not in roles:
                    raise ParameterError(f"controller {name!r} has no role {role!r}: {key}")
                roles[role] = str(value)
        expert_cls = {role: load_expert(expert) for role, expert in roles.items()}
        values: dict[str, dict[str, Any]] = {}
        for key, value in assignments.items():
            head, dot, tail = key.partition(".")
            if head == "roles" and dot:
                continue
            if dot and (head == "meta" or head in roles):
                values.setdefault(head, {})[tail] = value
            elif dot:
                raise ParameterError(
                    f"unknown component {head!r} in --set {key}; controller {name!r} has: "
                    f"{', '.join([*others, 'meta', *sorted(roles)])}"
                )
            else:
                targets = [r for r, c in expert_cls.items() if key in _param_names(c)]
                if not targets and key in _param_names(meta_cls):
                    targets = ["meta"]
                if not targets:
                    hint = " or ".join([f"ROLE.{key}", *(f"{o}.{key}" for o in others)])
                    raise ParameterError(
                        f"no component of controller {name!r} has a parameter {key!r} (use {hint})"
                    )
                for role in targets:
                    values.setdefault(role, {})[key] = value
        for role, v in values.items():  # in the order given: the first bad value is named
            values[role] = build_params(
                meta_cls.Params if role == "meta" else expert_cls[role].Params, v, role
            )
        params_cls: dict[str, type] = {r: c.Params for r, c in expert_cls.items()}
        params_cls["meta"] = meta_cls.Params
        built = {r: values.get(r) or build_params(c, {}, r) for r, c in params_cls.items()}
        return cls(
            name,
            meta_cls,
            built["meta"],
            {r: Role(e, expert_cls[r], built[r]) for r, e in sorted(roles.items())},
        )


def flat_assignments(params: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """``{"roles": {"mf": "kalman"}, "mb": {"tau": 1}}`` -> ``{"roles.mf": "kalman",
    "mb.tau": 1}``: the nested form some callers build, as :meth:`Controller.resolve` reads it."""
    return {f"{part}.{key}": v for part, values in params.items() for key, v in values.items()}


def _param_names(cls: type[Expert] | type[MetaController]) -> set[str]:
    return {f.name for f in dataclasses.fields(cls.Params)}
