"""The tasks habitbench can run, found by entry point like experts and meta-controllers.

Groups (``setup.cfg`` ``[options.entry_points]``, or any installed package's):

* ``habitbench.tasks``: ``NAME = module:Plugin`` (a :class:`tasks.base.TaskPlugin` subclass);
* ``habitbench.task_backends``: ``TASK.BACKEND = module:TaskClass`` (a :class:`tasks.base.Task`
  subclass taking ``(config, seed=...)``), e.g. the PyBullet world as ``conveyor.bullet``.

Every task has its own ``reference`` backend; the registry knows no task by name.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from decision.registry import available, load, register_kind
from habitbench_errors import ConfigError
from tasks.base import Case, Column, Task, TaskPlugin
from tasks.params import coerce_task_params

TASK_GROUP = "habitbench.tasks"
BACKEND_GROUP = "habitbench.task_backends"
REFERENCE = "reference"

register_kind(TASK_GROUP, "task", TaskPlugin)
register_kind(BACKEND_GROUP, "task backend", Task)

_PLUGINS: dict[str, TaskPlugin] = {}


def task_names() -> list[str]:
    """Registered task names."""
    return sorted(available(TASK_GROUP))


def get_task(name: str) -> TaskPlugin:
    """The plugin of task ``name`` (one instance per process)."""
    plugin = _PLUGINS.get(name)
    if plugin is None:
        plugin = _PLUGINS[name] = load(TASK_GROUP, name)()
    return plugin


def _loadable_plugins() -> list[TaskPlugin]:
    """Every registered task's plugin that loads (one that does not declares nothing)."""
    out = []
    for name in task_names():
        try:
            out.append(get_task(name))
        except ConfigError:
            continue
    return out


def task_columns(name: str | None) -> tuple[Column, ...]:
    """The per-decision columns of task ``name`` (:attr:`TaskPlugin.columns`); ``None`` or
    a task not installed: those of every registered task (a bag that does not name its
    task, or names one unknown here, is read with every column a task declares)."""
    if name is not None:
        try:
            return tuple(get_task(name).columns)
        except ConfigError:
            pass
    out: dict[str, Column] = {}
    for plugin in _loadable_plugins():
        for column in plugin.columns:
            out.setdefault(column.name, column)
    return tuple(out.values())


def task_topics(name: str | None) -> dict[str, str]:
    """The per-decision topics of task ``name`` (:attr:`TaskPlugin.topics`: name -> ROS
    message type); ``None``: those of every registered task (what a recorder that does not
    know its task yet subscribes to). A task's topics are its own: the recording layer knows
    only the architecture's (:mod:`recording.topics`)."""
    if name is None:
        plugins = _loadable_plugins()
    else:
        try:
            plugins = [get_task(name)]
        except ConfigError:  # not installed: no topics of its own
            plugins = []
    out: dict[str, str] = {}
    for plugin in plugins:
        for topic, msgtype in plugin.topics.items():
            out.setdefault(topic, msgtype)
    return out


def backends(name: str) -> tuple[str, ...]:
    """The backends of a task: its reference, then those registered for it."""
    prefix = name + "."
    extra = sorted(k[len(prefix) :] for k in available(BACKEND_GROUP) if k.startswith(prefix))
    return (REFERENCE, *extra)


def get_case(plugin: TaskPlugin, case: str) -> Case:
    try:
        return plugin.cases[case]
    except KeyError:
        raise ConfigError(
            f"task {plugin.name!r} has no case {case!r}; choose {', '.join(plugin.cases)}"
        ) from None


def build_config(plugin: TaskPlugin, case: str, settings: Mapping[str, Any]) -> Any:
    """The task's config for a case: the case's own settings, then the user's (which win),
    each converted and checked."""
    values = plugin.expand_settings({**get_case(plugin, case).params, **settings})
    return plugin.Config(**coerce_task_params(plugin.Config(), values))


def check_backend(name: str, backend: str) -> None:
    names = backends(name)
    if backend not in names:
        raise ConfigError(f"task {name!r} has no backend {backend!r}; choose {', '.join(names)}")


def make_task(plugin: TaskPlugin, backend: str, config: Any, seed: int, **options: Any) -> Task:
    """Build the task on a backend; ``options`` go to a registered backend's constructor
    (e.g. the PyBullet world's ``gui``), never to the reference."""
    check_backend(plugin.name, backend)
    if backend == REFERENCE:
        return plugin.make_reference(config, seed)
    cls = load(BACKEND_GROUP, f"{plugin.name}.{backend}")
    return cls(config, seed=seed, **options)
