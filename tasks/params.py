"""Task settings given as text (``--set task.FIELD=VALUE``), converted to a config's types."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from decision.base import coerce_value
from decision.errors import ParameterError
from habitbench_errors import ConfigError


def coerce_task_params(defaults: Any, values: Mapping[str, Any]) -> dict[str, Any]:
    """Convert string task parameters to the types of ``defaults`` (a dataclass instance)."""
    fields = {f.name: f for f in dataclasses.fields(defaults)}
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key not in fields:
            raise ConfigError(f"unknown task parameter {key!r}; known: {', '.join(fields)}")
        default = getattr(defaults, key)
        try:
            if isinstance(value, str) and isinstance(default, tuple):
                parts = [p for p in value.replace(":", ",").split(",") if p]
                value = tuple(coerce_value(f"task.{key}", p, type(default[0])) for p in parts)
            elif isinstance(value, str) or isinstance(default, float):
                value = coerce_value(f"task.{key}", value, type(default))
        except ParameterError as exc:
            raise ConfigError(f"{exc}; the default is {default!r}") from None
        if isinstance(default, tuple) and (
            not isinstance(value, tuple | list) or len(value) != len(default)
        ):
            # a tuple setting has the default's arity (a zone is (start, end)): checked here,
            # once, for every way settings arrive (--set, --grid, ros sim --set, gym.make)
            raise ConfigError(
                f"task.{key} needs {len(default)} comma-separated values like "
                f"{','.join(map(str, default))}, got {value!r}"
            )
        out[key] = value
    return out
