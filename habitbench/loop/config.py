"""Resolving ``--set KEY=VALUE`` options into per-component parameters.

Keys:

* ``<role>.<param>`` (e.g. ``mf.alpha``, ``mb.budget_s``): one expert of the controller;
* ``meta.<param>``: the meta-controller;
* ``roles.<role>=<expert>``: swap the expert plugin that fills a role;
* ``task.<field>``: a task parameter (e.g. ``task.belt_speed``);
* a bare ``<param>`` (e.g. ``alpha``): every expert of the controller that has it, or else
  the meta-controller. It is an error if nothing has it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from decision.controller import Controller
from habitbench.errors import ConfigError

__all__ = ["parse_assignments", "resolve", "with_task_defaults"]


def parse_assignments(items: Iterable[str], option: str = "--set") -> dict[str, str]:
    """``["a=1", "b.c=x"]`` -> ``{"a": "1", "b.c": "x"}``; refuses malformed items."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key or not value.strip():
            raise ConfigError(f"{option} expects KEY=VALUE, got {item!r}")
        out[key] = value.strip()
    return out


def with_task_defaults(task: str, controller: str, sets: Mapping[str, Any]) -> dict[str, Any]:
    """``sets`` over the settings the task gives ``controller`` by default
    (:attr:`tasks.base.TaskPlugin.controller_defaults`): the user's ``--set`` wins."""
    from tasks.registry import get_task

    defaults = get_task(task).controller_defaults.get(controller, {})
    return {**defaults, **dict(sets)}


def resolve(controller: str, assignments: Mapping[str, Any]) -> tuple[Controller, dict[str, Any]]:
    """Split assignments into the controller's and the task's; resolve the controller.

    The controller's keys are loaded and validated once, by
    :meth:`decision.controller.Controller.resolve`; the result is what
    :meth:`decision.layer.DecisionLayer.build` builds the layer from. The task's (``task.*``,
    without the prefix) are checked when the task's config is built.

    Returns:
        ``(controller, task_params)``.
    """
    task_params = {k[5:]: v for k, v in assignments.items() if k.startswith("task.")}
    rest = {k: v for k, v in assignments.items() if not k.startswith("task.")}
    return Controller.resolve(controller, rest, others=("task",)), task_params
