"""Bounds and value checks shared by every configuration section (plain Python)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxmtt.config.errors import ConfigError, FieldPath, as_path, format_key_path, show_value

# Bounds that keep every number the program computes finite and every integer within its type
# (float32 reaches 3.4e38, int32 2.1e9), with room for squares and products: map coordinates and
# lengths up to 1e6 m (squared distances 1e12), speeds up to 1e4 m/s, times up to a day.
#: Largest absolute map coordinate (m).
COORD_MAX = 1e6
#: Largest length: field of view, ranges, flight lengths (m).
LENGTH_MAX = 1e6
#: Largest speed (m/s).
SPEED_MAX = 1e4
#: Largest sensing step ``sim.dt`` (s) and control period ``dt * steps_per_epoch`` (s).
DT_MAX = 3600.0
PERIOD_MAX = 86400.0
#: Most sensing steps in one trial, ``epochs * steps_per_epoch`` (the step counter is int32).
STEPS_MAX = 10_000_000
#: Most agents in a scenario.
AGENTS_MAX = 1024
#: Most imagined rollouts in one Q-value batch, ``population * samples`` (memory of one call).
ROLLOUTS_MAX = 10_000_000


def _fmt_field(owner: str, name: FieldPath) -> str:
    return format_key_path((owner, *as_path(name)))


def check_number(
    owner: str,
    name: FieldPath,
    value: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    integer: bool = False,
) -> Any:
    """Raise :class:`ConfigError` unless ``value`` is a finite number within the interval.

    Booleans are not numbers here. Returns ``value`` unchanged.
    """
    kind = "an integer" if integer else "a number"
    lo_s = "-inf" if lo is None else repr(lo)
    hi_s = "inf" if hi is None else repr(hi)
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    interval = f"{left}{lo_s}, {hi_s}{right}"
    ok_type = isinstance(value, int) if integer else isinstance(value, int | float)
    if isinstance(value, bool) or not ok_type or not math.isfinite(value):
        where = f" in {interval}" if lo is not None or hi is not None else ""
        raise ConfigError(owner, name, f" must be {kind}{where}, got {show_value(value)}")
    bad_lo = lo is not None and (value <= lo if lo_open else value < lo)
    bad_hi = hi is not None and (value >= hi if hi_open else value > hi)
    if bad_lo or bad_hi:
        raise ConfigError(owner, name, f" = {value!r} is out of range: allowed {interval}")
    return value


def check_choice(owner: str, name: FieldPath, value: Any, choices: tuple[str, ...]) -> None:
    """Raise :class:`ConfigError` unless ``value`` is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        allowed = ", ".join(f'"{c}"' for c in choices)
        raise ConfigError(
            owner, name, f" = {show_value(value)} is not allowed: choose one of {allowed}"
        )


def check_bool(owner: str, name: FieldPath, value: Any) -> bool:
    """Raise :class:`ConfigError` unless ``value`` is ``True`` or ``False``."""
    if not isinstance(value, bool):
        raise ConfigError(owner, name, f" must be a boolean (true/false), got {show_value(value)}")
    return value


def check_covariance(
    owner: str, name: FieldPath, value: Any, dim: int, *, limit: float | None = None
) -> tuple[tuple[float, ...], ...]:
    """Validate a ``dim x dim`` symmetric positive-definite matrix given as nested sequences.

    ``limit`` (when given) bounds every entry to ``[-limit, limit]``.
    """
    path = as_path(name)
    shown = show_value(value)
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray):
        raise ConfigError(owner, path, f" = {shown} must be a {dim}x{dim} matrix (list of lists)")
    rows = []
    for i, row in enumerate(value):
        if isinstance(row, str) or not isinstance(row, Sequence | np.ndarray):
            raise ConfigError(
                owner, path, f" = {shown} must be a {dim}x{dim} matrix: row {i} is not a list"
            )
        lo, hi = (None, None) if limit is None else (-limit, limit)
        rows.append(
            tuple(
                float(check_number(owner, (*path, i, j), v, lo=lo, hi=hi))
                for j, v in enumerate(row)
            )
        )
    if len(rows) != dim or any(len(r) != dim for r in rows):
        lengths = ", ".join(str(len(r)) for r in rows) or "-"
        raise ConfigError(
            owner,
            path,
            f" = {shown} must be a square {dim}x{dim} matrix, got {len(rows)} rows of lengths "
            f"{lengths}",
        )
    a = np.array(rows)
    if not np.allclose(a, a.T, rtol=1e-9, atol=1e-12):
        raise ConfigError(
            owner,
            path,
            f" = {shown} must be symmetric: allowed a symmetric positive-definite {dim}x{dim} "
            "matrix",
        )
    if np.min(np.linalg.eigvalsh(a)) <= 0:
        raise ConfigError(
            owner, path, f" = {shown} must be positive definite (all eigenvalues > 0)"
        )
    return tuple(rows)


def check_sequence(owner: str, path: FieldPath, value: Any, what: str) -> tuple:
    """Raise :class:`ConfigError` unless ``value`` is a sequence (``what`` names it); as a tuple."""
    if isinstance(value, str | bytes | dict) or not isinstance(value, Sequence | np.ndarray):
        raise ConfigError(owner, path, f" must be {what}, got {show_value(value)}")
    return tuple(value)


def check_point(
    owner: str, name: FieldPath, value: Any, *, bound: float | None = None
) -> tuple[float, float]:
    """Validate an ``(x, y)`` pair of finite numbers; return it as a tuple of floats.

    ``bound`` (when given) bounds both coordinates to ``[-bound, bound]``.
    """
    path = as_path(name)
    seq = check_sequence(owner, path, value, "a point [x, y]")
    if len(seq) != 2:
        raise ConfigError(
            owner,
            path,
            f" = {show_value(value)} must be a point [x, y] (2 numbers), got {len(seq)}",
        )
    lim = {} if bound is None else {"lo": -bound, "hi": bound}
    return tuple(float(check_number(owner, (*path, i), v, **lim)) for i, v in enumerate(seq))


def check_interval(
    owner: str,
    name: FieldPath,
    value: Any,
    *,
    strict: bool = True,
    lo: float | None = None,
    bound: float | None = None,
) -> tuple[float, float]:
    """Validate a ``(low, high)`` pair with ``low < high`` (``<=`` unless ``strict``).

    ``lo`` (when given) is an exclusive lower bound on ``low``; ``bound`` (when given) bounds
    both numbers to ``[-bound, bound]``.
    """
    path = as_path(name)
    seq = check_sequence(owner, path, value, "a pair [low, high]")
    if len(seq) != 2:
        raise ConfigError(
            owner,
            path,
            f" = {show_value(value)} must be a pair [low, high], got {len(seq)} numbers",
        )
    lim = {} if bound is None else {"lo": -bound, "hi": bound}
    a, b = (float(check_number(owner, (*path, i), v, **lim)) for i, v in enumerate(seq))
    if lo is not None and a <= lo:
        raise ConfigError(owner, path, f" = {show_value(value)}: low must be > {lo!r}")
    if (a >= b) if strict else (a > b):
        rel = "<" if strict else "<="
        raise ConfigError(owner, path, f" = {show_value(value)}: need low {rel} high")
    return (a, b)


def check_float(owner: str, name: FieldPath, value: Any, **kw: Any) -> float:
    """:func:`check_number`, returning the value as a Python float."""
    return float(check_number(owner, name, value, **kw))


def set_field(obj: Any, name: str, value: Any) -> None:
    """Store a normalised value on a frozen dataclass (from its checks)."""
    object.__setattr__(obj, name, value)


def plain(value: Any) -> Any:
    """Tuples to lists, recursively (for JSON / TOML output)."""
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    return value
