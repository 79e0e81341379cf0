"""Task settings given as text (``--set task.FIELD=VALUE``), converted to a config's types."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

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
            if isinstance(value, str):
                if isinstance(default, tuple):
                    parts = [p for p in value.replace(":", ",").split(",") if p]
                    value = tuple(type(default[0])(p) for p in parts)
                elif isinstance(default, bool):
                    value = value.lower() in ("1", "true", "yes", "on")
                else:
                    value = type(default)(value)
        except ValueError:
            raise ConfigError(f"task.{key} must be like {default!r}, got {value!r}") from None
        out[key] = value
    return out
