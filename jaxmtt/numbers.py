"""A scenario split into its *shape* (static) and its *numbers* (data).

A compiled trial depends on what fixes array shapes and program structure: the numbers of agents,
targets, track and measurement slots, epochs, steps, samples, population and generations, the
horizon, and every choice (reward, association, weights, ...). Everything else -- sensor
``alpha``, ``fov`` and ``r0``, speeds, radii, detection and gate probabilities, thresholds,
noise scales, ``dt``, the communication range, DE ``F`` and ``CR``, the map's coordinates and
the agents' starts -- is a number that the compiled program can take as an *argument*. So an
edit that changes only numbers reuses the compiled program (in this process and through JAX's
persistent compilation cache), and a sweep over a number runs one program for every point.

* :func:`split` turns a validated :class:`~jaxmtt.config.Scenario` into ``(shape, numbers)``:
  ``shape`` is the same scenario with every number replaced by a :class:`Number` placeholder
  (hashable, equal for two scenarios that differ only in numbers or labels), ``numbers`` a
  tuple of numpy arrays in a fixed order;
* :func:`fill` puts numbers (numpy arrays, JAX arrays or tracers) back into a shape, giving a
  scenario whose numeric fields are arrays. The kernels read it exactly like a plain scenario:
  they use its numbers in array arithmetic, never in Python control flow;
* :func:`number_paths` names the numbers (``agents[0].sensor.alpha``, ``tracker.p_g``, ...).

Labels are not shapes: a scenario's ``name`` (:data:`LABEL_FIELDS`, what describes a scenario
and never enters its arithmetic) reads :data:`LABEL` in every shape, so a renamed copy with one
number changed runs the compiled program of the original (in this process and from the stored
programs of :mod:`jaxmtt.experiments.program_cache`). Results still carry the scenario's own
name: it is read from the scenario, never from its shape.

What stays static although it is a float: a ``sim.clutter_rate`` of exactly 0 (no clutter is
drawn at all; any positive rate is data), a ``consensus.p_loss`` of exactly 0 (no message-loss
draw at all: the fault-free program; any positive probability is data) and ``None`` defaults
such as ``agents[i].d0`` (the FoV diagonal, computed from the traced ``fov``). The ground truth
is not in the shape or the numbers: the closed loop takes it as an array argument
(:func:`jaxmtt.experiments.executor.trial_truth`), so the truth's settings (routes, speeds, Levy
law, seeds) never recompile the trial either; the shape keeps only the number of targets.

Nothing here imports JAX: a shape is plain Python, usable as a ``jax.jit`` static argument.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from jaxmtt.config import Scenario, TruthConfig

__all__ = [
    "LABEL",
    "LABEL_FIELDS",
    "Number",
    "TruthShape",
    "fill",
    "number_paths",
    "replace",
    "split",
]

#: Float fields whose value 0 selects a different program (kept static when 0).
STATIC_WHEN_ZERO = frozenset({"sim.clutter_rate", "consensus.p_loss"})

#: Descriptive fields (paths): they label a scenario and shape no program. Every shape holds
#: :data:`LABEL` there, so they enter neither ``jax.jit``'s cache nor the stored programs' key.
LABEL_FIELDS = frozenset({"name"})

#: What a descriptive field reads in a shape (and in a scenario filled from one).
LABEL = "scenario"


@dataclasses.dataclass(frozen=True)
class Number:
    """Placeholder of a number in a scenario's shape.

    Attributes:
        shape: The array shape of the number (``()`` for a scalar, ``(2,)`` for a point, ...).
    """

    shape: tuple[int, ...] = ()


@dataclasses.dataclass(frozen=True)
class TruthShape:
    """What a compiled trial knows of the truth configuration: the number of targets.

    Attributes:
        num_targets: Number of targets (fixes the truth arrays' shapes).
    """

    num_targets: int


def _is_numeric_tuple(value: tuple) -> bool:
    """A non-empty tuple of floats, or of such tuples (a point, a rectangle, a route)."""
    if not value:
        return False
    return all(
        (isinstance(v, float) and not isinstance(v, bool))
        or (isinstance(v, tuple) and _is_numeric_tuple(v))
        for v in value
    )


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _fields(obj: Any) -> set[str]:
    return {f.name for f in dataclasses.fields(obj)}


def _walk_split(obj: Any, path: str, out: list[tuple[str, np.ndarray]]) -> Any:
    if isinstance(obj, TruthConfig):
        return TruthShape(obj.num_targets)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        new = object.__new__(type(obj))
        names = _fields(obj)
        for k, v in vars(obj).items():
            sub = _join(path, k)
            if sub in LABEL_FIELDS:
                v = LABEL
            elif k in names:
                v = _walk_split(v, sub, out)
            object.__setattr__(new, k, v)
        return new
    if isinstance(obj, float) and not isinstance(obj, bool):
        if path in STATIC_WHEN_ZERO and obj == 0.0:
            return obj
        out.append((path, np.asarray(obj, np.float64)))
        return Number(())
    if isinstance(obj, tuple):
        if _is_numeric_tuple(obj):
            try:
                a = np.asarray(obj, np.float64)
            except ValueError:  # ragged, e.g. polygons of different vertex counts: per element
                a = None
            if a is not None:
                out.append((path, a))
                return Number(tuple(a.shape))
        return tuple(_walk_split(v, _join(path, i), out) for i, v in enumerate(obj))
    return obj


def _split(scenario: Scenario) -> tuple[Scenario, list[tuple[str, np.ndarray]]]:
    if not isinstance(scenario, Scenario):
        raise TypeError(f"split needs a jaxmtt.config.Scenario, got {type(scenario).__name__}")
    out: list[tuple[str, np.ndarray]] = []
    return _walk_split(scenario, "", out), out


def split(scenario: Scenario) -> tuple[Scenario, tuple[np.ndarray, ...]]:
    """Split a scenario into its shape and its numbers.

    Args:
        scenario: A validated scenario.

    Returns:
        ``(shape, numbers)``: ``shape`` is a hashable scenario with :class:`Number` placeholders
        (:class:`TruthShape` for the truth, :data:`LABEL` for the name); two scenarios have
        equal shapes exactly when they differ only in numbers, labels (:data:`LABEL_FIELDS`)
        and truth settings other than the number of targets.
        ``numbers`` is a tuple of float64 numpy arrays, in the order of :func:`number_paths`.
    """
    shape, out = _split(scenario)
    return shape, tuple(a for _, a in out)


def number_paths(scenario: Scenario) -> tuple[str, ...]:
    """The dotted paths of a scenario's numbers, in the order of :func:`split`.

    Paths follow the fields of :class:`~jaxmtt.config.Scenario`, e.g. ``sim.dt``,
    ``agents[1].sensor.alpha``, ``agents[0].start``, ``map.rects``.
    """
    return tuple(p for p, _ in _split(scenario)[1])


def _walk_fill(obj: Any, numbers: Iterator[Any]) -> Any:
    if isinstance(obj, Number):
        return next(numbers)
    if isinstance(obj, TruthShape):
        return obj
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        new = object.__new__(type(obj))
        names = _fields(obj)
        for k, v in vars(obj).items():
            object.__setattr__(new, k, _walk_fill(v, numbers) if k in names else v)
        return new
    if isinstance(obj, tuple):
        return tuple(_walk_fill(v, numbers) for v in obj)
    return obj


def fill(shape: Scenario, numbers: Sequence[Any]) -> Scenario:
    """Put ``numbers`` (as returned by :func:`split`, or arrays of the same shapes) into ``shape``.

    The result is not validated again (its numbers may be tracers): fill only numbers that come
    from :func:`split` of validated scenarios.

    Raises:
        ValueError: If the count of numbers does not match the shape.
    """
    it = iter(numbers)
    try:
        out = _walk_fill(shape, it)
    except StopIteration:
        raise ValueError(
            f"fill got {len(numbers)} numbers for a shape with {count(shape)}"
        ) from None
    rest = sum(1 for _ in it)
    if rest:
        raise ValueError(f"fill got {rest} numbers more than the shape has placeholders")
    return out


def count(shape: Scenario) -> int:
    """Number of :class:`Number` placeholders in a shape."""
    n = 0

    def walk(obj: Any) -> None:
        nonlocal n
        if isinstance(obj, Number):
            n += 1
        elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            for f in dataclasses.fields(obj):
                walk(getattr(obj, f.name))
        elif isinstance(obj, tuple):
            for v in obj:
                walk(v)

    walk(shape)
    return n


def replace(obj: Any, **changes: Any) -> Any:
    """``dataclasses.replace`` without the validation of ``__post_init__``.

    For a configuration whose numbers may be arrays (:func:`fill`): the changed fields must be
    valid values (e.g. ``horizon=1`` for the greedy planner).
    """
    new = object.__new__(type(obj))
    for k, v in vars(obj).items():
        object.__setattr__(new, k, v)
    names = _fields(obj)
    for k, v in changes.items():
        if k not in names:
            raise TypeError(f"{type(obj).__name__} has no field {k!r}")
        object.__setattr__(new, k, v)
    return new
