"""Task settings given as text (``--set task.FIELD=VALUE``), converted to a config's types."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from decision.base import coerce_value
from decision.errors import ParameterError
from tasks.errors import ConfigError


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
            elif isinstance(value, str):
                value = coerce_value(f"task.{key}", value, type(default))
        except ParameterError:
            raise ConfigError(f"task.{key} must be like {default!r}, got {value!r}") from None
        out[key] = value
    return out
