"""Parameter sweeps: ``jaxmtt run --sweep KEY=V1,V2,...``.

A sweep runs the same policies and trials at every point of a grid of scenario values. Keys are
dotted paths of the scenario file (``sim.noise_scale``, ``tracker.p_d``, ``agents[1].alpha``;
``agents[*].alpha`` sets every agent), values numbers; several ``--sweep`` options form the
grid of all their combinations. Every point is validated before anything is compiled (an error
names the key, the value and the allowed range).

A point that changes only numbers has the same scenario *shape* (:mod:`jaxmtt.numbers`) as the
others, so it runs the very same compiled trial program: a sweep over ``alpha`` compiles each
policy once, whatever the number of points. A key that changes shapes or program structure
(``planner.horizon``, ``tracker.max_tracks``, ...) is allowed; its points compile their own
programs, and the run says so before it starts.

Each point writes one ordinary results directory, ``OUT/<key>=<value>[,<key>=<value>...]``,
with the same files as a plain ``jaxmtt run`` of that point (byte for byte: it is the same
program on the same keys), and ``OUT/sweep.json`` lists the points. ``jaxmtt report OUT`` and
``jaxmtt plot OUT`` show OSPA against the swept value(s).
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from jaxmtt.config import Scenario

SWEEP_FILE = "sweep.json"
SWEEP_FORMAT = 1

#: One part of a dotted key: a name, optionally with an index or ``*`` (``agents[1]``).
_KEY_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+|\*)\])?\Z")


@dataclass(frozen=True)
class SweepAxis:
    """One swept key and its values.

    Attributes:
        key: Dotted path in the scenario file (``agents[*].alpha``).
        values: The values, in the order given.
    """

    key: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class SweepPoint:
    """One point of the grid.

    Attributes:
        values: ``{key: value}`` of this point.
        name: Its results directory's name, ``key=value[,key=value...]``.
        scenario: The validated scenario of the point.
    """

    values: dict[str, float]
    name: str
    scenario: Scenario


def _number(text: str, key: str) -> float | int:
    t = text.strip()
    try:
        v: float | int = int(t)
    except ValueError:
        try:
            v = float(t)
        except ValueError:
            raise ValueError(f"--sweep {key}: {t!r} is not a number") from None
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError(f"--sweep {key}: {t!r} is not a finite number")
    return v


def parse_sweep(specs: Sequence[str]) -> list[SweepAxis]:
    """Parse ``--sweep`` options (``KEY=V1,V2,...``; each key at most once).

    Raises:
        ValueError: On a malformed option (the message shows the expected form).
    """
    axes: list[SweepAxis] = []
    for spec in specs:
        key, eq, values = spec.partition("=")
        key = key.strip()
        if not eq or not key or not values.strip():
            raise ValueError(
                f"--sweep {spec!r}: expected KEY=V1,V2,... (e.g. --sweep agents[*].alpha=0.05,0.1)"
            )
        parts = key.split(".")
        if not all(_KEY_RE.match(p) for p in parts):
            raise ValueError(
                f"--sweep {spec!r}: {key!r} is not a dotted key path of the scenario file (e.g. "
                "sim.noise_scale, tracker.p_d, agents[0].alpha, agents[*].alpha)"
            )
        if any(a.key == key for a in axes):
            raise ValueError(f"--sweep {key}: the key is given twice")
        vals = tuple(_number(v, key) for v in values.split(","))
        if len(set(vals)) != len(vals):
            raise ValueError(f"--sweep {spec!r}: a value is repeated")
        axes.append(SweepAxis(key, vals))
    return axes


def _set_path(d: dict[str, Any], key: str, value: float | int) -> None:
    """Set ``key`` (dotted, with ``[i]`` or ``[*]``) in the TOML-shaped dict ``d``."""
    nodes: list[Any] = [d]
    parts = key.split(".")
    for depth, part in enumerate(parts):
        m = _KEY_RE.match(part)
        assert m is not None  # parse_sweep checked the key
        name, index = m.group(1), m.group(2)
        last = depth == len(parts) - 1
        nxt: list[Any] = []
        for node in nodes:
            if not isinstance(node, dict) or name not in node:
                where = ".".join(parts[:depth]) or "the top level"
                raise ValueError(f"--sweep {key}: the scenario has no key {name!r} in {where}")
            child = node[name]
            if index is None:
                if last:
                    _check_numeric(key, child)
                    node[name] = value
                else:
                    nxt.append(child)
                continue
            if not isinstance(child, list):
                raise ValueError(f"--sweep {key}: {name} is not a list (drop the [..])")
            idx = range(len(child)) if index == "*" else [int(index)]
            for i in idx:
                if i >= len(child):
                    raise ValueError(
                        f"--sweep {key}: {name} has {len(child)} entries: allowed indices "
                        f"0 to {len(child) - 1} (or *)"
                    )
                if last:
                    _check_numeric(key, child[i])
                    child[i] = value
                else:
                    nxt.append(child[i])
        nodes = nxt


def _check_numeric(key: str, current: Any) -> None:
    if current is not None and (isinstance(current, bool) or not isinstance(current, int | float)):
        raise ValueError(
            f"--sweep {key}: the scenario's value there is {current!r}, not a number: only "
            "numbers can be swept"
        )


def point_name(values: dict[str, float | int]) -> str:
    """The directory name of a point: ``key=value`` pairs joined by commas."""
    return ",".join(f"{k}={v!r}" for k, v in values.items())


def sweep_points(scenario: Scenario, axes: Sequence[SweepAxis]) -> list[SweepPoint]:
    """Every point of the grid, each a validated scenario (nothing is compiled).

    Raises:
        ValueError: If a key does not exist or holds no number, or a point is not a valid
            scenario (the message names the point and the scenario's own error).
    """
    from jaxmtt.config import ConfigError, ScenarioError
    from jaxmtt.config.toml_io import scenario_from_dict

    raw = scenario.to_dict(resolved=False)
    points = []
    for combo in itertools.product(*(a.values for a in axes)):
        values = {a.key: v for a, v in zip(axes, combo, strict=True)}
        d = copy.deepcopy(raw)
        for k, v in values.items():
            _set_path(d, k, v)
        try:
            sc = scenario_from_dict(d, source=f"sweep point {point_name(values)}")
        except (ScenarioError, ConfigError) as exc:
            raise ValueError(f"--sweep point {point_name(values)}: {exc}") from None
        points.append(SweepPoint(values, point_name(values), sc))
    return points


def shape_groups(points: Sequence[SweepPoint]) -> int:
    """How many distinct compiled-program shapes the points need (1 for numbers only)."""
    from jaxmtt.numbers import split

    return len({split(p.scenario)[0] for p in points})


def sweep_document(axes: Sequence[SweepAxis], points: Sequence[SweepPoint]) -> dict[str, Any]:
    """The ``sweep.json`` document: the axes and, per point, its values and directory."""
    return {
        "format": SWEEP_FORMAT,
        "axes": [{"key": a.key, "values": list(a.values)} for a in axes],
        "points": [{"dir": p.name, "values": dict(p.values)} for p in points],
    }


def read_sweep(path: str | Path) -> dict[str, Any] | None:
    """The sweep document of a sweep's output directory, or None if it is not one."""
    import json

    f = Path(path) / SWEEP_FILE
    if not f.is_file():
        return None
    doc = json.loads(f.read_text())
    if not isinstance(doc, dict) or doc.get("format") != SWEEP_FORMAT:
        raise ValueError(f"{f}: not a jaxmtt sweep file (format {SWEEP_FORMAT})")
    return doc
