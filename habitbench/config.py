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

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from decision.base import Expert, MetaController, build_params
from decision.errors import ParameterError
from decision.registry import load_expert, load_meta_controller
from habitbench.errors import ConfigError
from tasks.params import coerce_task_params

__all__ = ["coerce_task_params", "parse_assignments", "resolve"]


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


def _param_names(cls: type[Expert] | type[MetaController]) -> set[str]:
    return {f.name for f in dataclasses.fields(cls.Params)}


def resolve(
    controller: str, assignments: Mapping[str, Any]
) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """Split assignments into decision-layer params and task params, validating each.

    Returns:
        ``(params, task_params)``: params is ``{"meta": {...}, role: {...}, "roles": {...}}``
        as :meth:`decision.layer.DecisionLayer.build` takes it.
    """
    meta_cls = load_meta_controller(controller)
    roles = dict(meta_cls.roles)
    for key, value in assignments.items():
        if key.startswith("roles."):
            role = key.split(".", 1)[1]
            if role not in roles:
                raise ConfigError(f"controller {controller!r} has no role {role!r}: {key}")
            roles[role] = str(value)
    expert_cls = {role: load_expert(name) for role, name in roles.items()}
    params: dict[str, dict[str, Any]] = {}
    task_params: dict[str, Any] = {}
    for key, value in assignments.items():
        head, dot, tail = key.partition(".")
        if head == "roles":
            params.setdefault("roles", {})[tail] = value
        elif head == "task" and dot:
            task_params[tail] = value
        elif dot and head == "meta":
            params.setdefault("meta", {})[tail] = value
        elif dot and head in roles:
            params.setdefault(head, {})[tail] = value
        elif dot:
            raise ConfigError(
                f"unknown component {head!r} in --set {key}; controller {controller!r} has: "
                f"task, meta, {', '.join(sorted(roles))}"
            )
        else:
            targets = [r for r, c in expert_cls.items() if key in _param_names(c)]
            if not targets and key in _param_names(meta_cls):
                targets = ["meta"]
            if not targets:
                raise ConfigError(
                    f"no component of controller {controller!r} has a parameter {key!r} "
                    f"(use ROLE.{key} or task.{key})"
                )
            for role in targets:
                params.setdefault(role, {})[key] = value
    # validate now, so errors surface before any work starts
    for role, values in params.items():
        if role == "roles":
            continue
        cls = meta_cls if role == "meta" else expert_cls[role]
        try:
            build_params(cls.Params, values, role)
        except ParameterError as exc:
            raise ConfigError(str(exc)) from None
    return params, task_params
