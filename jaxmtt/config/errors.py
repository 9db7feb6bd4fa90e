"""Configuration errors and the helpers that word their messages (plain Python)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "ConfigError",
    "FieldPath",
    "ScenarioError",
    "ScenarioWarning",
    "format_key_path",
    "show_value",
]

FieldPath = str | tuple[str | int, ...]


def format_key_path(parts: Sequence[str | int]) -> str:
    """Render a field path: ``("map", "rects", 2, 0)`` -> ``"map.rects[2][0]"``."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        elif p:
            out += f".{p}" if out else p
    return out


def as_path(name: FieldPath) -> tuple[str | int, ...]:
    return (name,) if isinstance(name, str) else tuple(name)


def show_value(value: Any, limit: int = 120) -> str:
    """Format a value the way it is written in a TOML file (for error messages).

    Sequences print as ``[a, b]``, strings with double quotes, booleans as ``true``/``false``.
    Long results are shortened to ``limit`` characters.
    """

    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if v is None:
            return "(none)"
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {fmt(x)}" for k, x in v.items()) + "}"
        if isinstance(v, list | tuple):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        if isinstance(v, np.ndarray):
            return fmt(v.tolist())
        return repr(v)

    s = fmt(value)
    return s if len(s) <= limit else s[: limit - 3] + "..."


class ConfigError(ValueError):
    """An invalid configuration value.

    The message reads ``"<owner>.<path><detail>"``, e.g. ``"sensor.fov = -1 is out of range:
    allowed (0.0, inf)"``.

    Attributes:
        owner: Label of the object that raised (``"sensor"``, ``"tracker"``, ``"map"``, ...;
            ``""`` for :class:`Scenario`-level checks, whose paths start at the top level).
        path: Field path inside the owner: names and list indices, e.g. ``("rects", 2)``.
        detail: The rest of the message, starting right after the field name.
    """

    def __init__(self, owner: str, path: FieldPath, detail: str):
        self.owner = owner
        self.path = as_path(path)
        self.detail = detail
        super().__init__(format_key_path((owner, *self.path)) + detail)

    def __reduce__(self):  # keep picklable (worker processes)
        return (type(self), (self.owner, self.path, self.detail))


class ScenarioError(ValueError):
    """A scenario (file, dictionary or built-in name) cannot be loaded.

    The message names the source, the offending key path as written in the file (e.g.
    ``agents[1].fov``), its value and what is allowed. Raised by :mod:`jaxmtt.config.toml_io`
    and :mod:`jaxmtt.config.builtin_scenarios`; the command line prints it as ``error: <message>``.
    """


class ScenarioWarning(UserWarning):
    """A scenario setting that is valid but has no effect (e.g. one its ``kind`` ignores).

    Issued (with :func:`warnings.warn`) when a scenario file is loaded; the command line prints it
    as ``warning: <message>``.
    """
