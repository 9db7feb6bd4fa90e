"""The world sections: the map and its occluders, the random forest, routes and the truth.

Declared with :func:`jaxmtt.config.fields.setting` like the flat sections; their structured
fields (rectangles, polygons, routes, a replay file) are ``"custom"`` settings that each
section's ``_check`` validates. Plain Python: nothing here imports JAX.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import fields
from typing import Any

from jaxmtt.config.checks import (
    COORD_MAX,
    LENGTH_MAX,
    SPEED_MAX,
    check_float,
    check_interval,
    check_number,
    check_point,
    check_sequence,
    plain,
    set_field,
)
from jaxmtt.config.choices import FOREST_COUNTS, TRUTH_KINDS
from jaxmtt.config.errors import ConfigError, FieldPath, show_value
from jaxmtt.config.fields import section, setting
from jaxmtt.config.replay import ReplayData, parse_replay

__all__ = [
    "FOREST_CAPACITY_MAX",
    "FOREST_OVERFLOW_MAX",
    "FOREST_PROPOSALS_MAX",
    "ForestConfig",
    "MapConfig",
    "RouteConfig",
    "TruthConfig",
    "forest_capacity",
    "poisson_tail",
    "polygon_simplicity_problem",
]


def _orient(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _on_segment(a: Sequence[float], b: Sequence[float], c: Sequence[float]) -> bool:
    """Whether ``c``, collinear with ``a b``, lies on the closed segment ``a b``."""
    return min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])


def _segments_meet(p1, p2, q1, q2) -> bool:
    """Whether the closed segments ``p1 p2`` and ``q1 q2`` share a point (touching counts)."""
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0) and d1 != 0 and d2 != 0) and (
        (d3 > 0) != (d4 > 0) and d3 != 0 and d4 != 0
    ):
        return True
    return (
        (d1 == 0 and _on_segment(q1, q2, p1))
        or (d2 == 0 and _on_segment(q1, q2, p2))
        or (d3 == 0 and _on_segment(p1, p2, q1))
        or (d4 == 0 and _on_segment(p1, p2, q2))
    )


def polygon_simplicity_problem(pts: Sequence[tuple[float, float]]) -> str | None:
    """Why a closed polygon (vertices in order) is not simple; None when it is.

    Simple: no vertex repeated, and edges meet only where consecutive edges share their vertex
    (no crossing, touching or overlapping edges, no spike folding an edge back onto the next).
    """
    n = len(pts)
    seen: dict[tuple[float, float], int] = {}
    for i, p in enumerate(pts):
        if p in seen:
            return f"vertex {i} {show_value(p)} repeats vertex {seen[p]}"
        seen[p] = i
    edges = [(pts[i], pts[(i + 1) % n]) for i in range(n)]

    def show_edge(i: int) -> str:
        return f"edge {i} ({show_value(edges[i][0])} -> {show_value(edges[i][1])})"

    for i in range(n):
        a, b = edges[i]
        c = edges[(i + 1) % n][1]
        # consecutive edges a->b, b->c overlap when c folds back along a->b
        if (
            _orient(a, b, c) == 0
            and (a[0] - b[0]) * (c[0] - b[0]) + (a[1] - b[1]) * (c[1] - b[1]) > 0
        ):
            return f"{show_edge(i)} and {show_edge((i + 1) % n)} overlap (the boundary folds back)"
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:  # edge 0 and the last edge share vertex 0
                continue
            if _segments_meet(a, b, *edges[j]):
                return f"{show_edge(i)} meets {show_edge(j)}"
    return None


def _polygon_area(pts: Sequence[tuple[float, float]]) -> float:
    s = 0.0
    for (x0, y0), (x1, y1) in zip(pts, (*pts[1:], pts[0]), strict=True):
        s += x0 * y1 - x1 * y0
    return 0.5 * s


#: Largest probability, accepted by the capacity check, that a forest draws more circles than
#: it has slots (``map.forest.capacity``).
FOREST_OVERFLOW_MAX = 1e-6
#: Most circle slots of a forest, and most proposals per circle times slots (memory of a draw).
FOREST_CAPACITY_MAX = 4096
FOREST_PROPOSALS_MAX = 10_000_000


def poisson_tail(mean: float, k: int) -> float:
    """``P(N > k)`` for ``N ~ Poisson(mean)`` (plain Python, summed in log space)."""
    if mean <= 0:
        return 0.0
    j = k + 1
    log_p = -mean + j * math.log(mean) - math.lgamma(j + 1)
    total = 0.0
    while j < k + 100_000:
        p = math.exp(log_p)
        total += p
        if j > mean and p <= 1e-17 * total:
            break
        j += 1
        log_p += math.log(mean) - math.log(j)
    return min(total, 1.0)


def forest_capacity(mean: float, *, multiple: int = 8) -> int:
    """Circle slots for a Poisson(``mean``) count: the capacity check's rule, rounded up.

    The smallest multiple of ``multiple`` that the count exceeds with probability at most
    :data:`FOREST_OVERFLOW_MAX`.
    """
    k = int(mean)
    while poisson_tail(mean, k) > FOREST_OVERFLOW_MAX:
        k += 1
    return max(multiple, -(-k // multiple) * multiple)


@section("map.forest")
class ForestConfig:
    """A random forest: circular occluders drawn afresh for every trial (``[map.forest]``).

    The centres come from a non-overlapping (hard-core) Poisson process of intensity
    ``density`` over the canvas ``x_range x y_range`` (:func:`jaxmtt.world.forest.forest_circles`):
    the number of circles is ``N ~ Poisson(density * area)`` (``count = "poisson"``) or
    ``round(density * area)`` (``"fixed"``, the authors' code), and the circles are placed one
    after the other, each at the first of ``attempts`` uniform proposals whose centre is at
    least ``2 radius`` from every circle placed before (no overlap; touching allowed). A circle
    that finds no room within its proposals is left out. Every trial draws its own map from its
    key (the same map for every policy); ``docs/scenario.md``, "Circles and the forest".
    """

    radius: float = setting(
        5.0, doc="Radius of every circle (m).", lo=0.0, lo_open=True, hi=LENGTH_MAX
    )
    density: float = setting(
        0.003, doc="Expected circle centres per m^2 of the canvas.", lo=0.0, hi=10.0
    )
    x_range: tuple[float, float] | None = setting(
        None,
        kind="custom",
        doc="``(x_min, x_max)`` of the canvas the centres are drawn in (m); ``None`` (default): "
        "the map's ``x_range``.",
        allows="(none), or x_min < x_max, both in [-1e6, 1e6]",
    )
    y_range: tuple[float, float] | None = setting(
        None,
        kind="custom",
        doc="``(y_min, y_max)`` of the canvas (m); ``None`` (default): the map's ``y_range``.",
        allows="(none), or y_min < y_max, both in [-1e6, 1e6]",
    )
    count: str = setting(
        "poisson",
        doc='``"poisson"`` (the number of circles is Poisson-distributed) or ``"fixed"`` (always '
        "``round(density * area)`` circles, as the authors' ``poisson_map.py``).",
        choices=FOREST_COUNTS,
    )
    capacity: int = setting(
        96,
        doc="Circle slots (a static array size). The scenario check needs ``P(N > capacity) <= "
        '1e-6`` (``"poisson"``) or ``round(density * area) <= capacity`` (``"fixed"``); every '
        "slot costs in every occlusion test.",
        lo=1,
        hi=FOREST_CAPACITY_MAX,
    )
    attempts: int = setting(
        256,
        doc="Uniform proposals per circle before it is left out; ``capacity * attempts <= 10^7``.",
        lo=1,
        hi=100_000,
    )

    def _check(self) -> None:
        o = "map.forest"
        for name in ("x_range", "y_range"):
            if getattr(self, name) is not None:
                set_field(self, name, check_interval(o, name, getattr(self, name), bound=COORD_MAX))
        if self.capacity * self.attempts > FOREST_PROPOSALS_MAX:
            raise ConfigError(
                o,
                "attempts",
                f" = {self.attempts} times capacity = {self.capacity} is "
                f"{self.attempts * self.capacity} proposals per map: allowed at most "
                f"{FOREST_PROPOSALS_MAX}",
            )

    def canvas(self, map_cfg: MapConfig) -> tuple[tuple[float, float], tuple[float, float]]:
        """The canvas ``(x_range, y_range)``: this forest's, or the map's where unset."""
        return (self.x_range or map_cfg.x_range, self.y_range or map_cfg.y_range)

    def expected_count(self, map_cfg: MapConfig) -> float:
        """``density * area`` of the canvas: the mean number of circles per map."""
        (x0, x1), (y0, y1) = self.canvas(map_cfg)
        return self.density * (x1 - x0) * (y1 - y0)

    def to_dict(self, map_cfg: MapConfig | None = None) -> dict[str, Any]:
        """Fields as a JSON-ready dictionary; with ``map_cfg`` an unset canvas is resolved."""
        d = {f.name: plain(getattr(self, f.name)) for f in fields(self)}
        if map_cfg is not None:
            xr, yr = self.canvas(map_cfg)
            d["x_range"], d["y_range"] = list(xr), list(yr)
        return d


@section("map")
class MapConfig:
    """The area and its occluding regions (vegetation)."""

    x_range: tuple[float, float] = setting(
        (-40.0, 100.0),
        kind="custom",
        doc="``(x_min, x_max)`` of the area (m).",
        allows="x_min < x_max, both in [-1e6, 1e6]",
    )
    y_range: tuple[float, float] = setting(
        (-20.0, 80.0),
        kind="custom",
        doc="``(y_min, y_max)`` of the area (m).",
        allows="y_min < y_max, both in [-1e6, 1e6]",
    )
    rects: tuple[tuple[float, float, float, float], ...] = setting(
        (),
        kind="custom",
        doc="Occluding rectangles ``(x_min, x_max, y_min, y_max)`` (they may reach outside the "
        "area).",
        allows="at most 10000; x_min <= x_max, y_min <= y_max, coordinates in [-1e7, 1e7]",
    )
    polygons: tuple[tuple[tuple[float, float], ...], ...] = setting(
        (),
        kind="custom",
        doc="Occluding simple polygons (edges meet only at the vertex consecutive edges share: "
        "no bow-ties), non-zero area.",
        allows="at most 1000, each 3 to 1000 (x, y) vertices in [-1e7, 1e7]",
    )
    circles: tuple[tuple[float, float, float], ...] = setting(
        (),
        kind="custom",
        doc="Occluding circles ``(x, y, r)`` (a point on the circle is inside).",
        allows="at most 10000; centre in [-1e7, 1e7], radius in (0, 1e6]",
    )
    forest: ForestConfig | None = setting(
        None,
        kind="custom",
        doc="Random circles drawn afresh for every trial (:class:`ForestConfig`, the "
        "``[map.forest]`` table), or ``None`` (default: none).",
        allows="(none) or a [map.forest] table",
    )

    def _check(self) -> None:
        o = "map"
        set_field(self, "x_range", check_interval(o, "x_range", self.x_range, bound=COORD_MAX))
        set_field(self, "y_range", check_interval(o, "y_range", self.y_range, bound=COORD_MAX))
        what = "a list of rectangles [x_min, x_max, y_min, y_max]"
        rects = []
        rect_seq = check_sequence(o, "rects", self.rects, what)
        if len(rect_seq) > 10_000:
            raise ConfigError(o, "rects", f" has {len(rect_seq)} rectangles: allowed at most 10000")
        for i, r in enumerate(rect_seq):
            r_seq = check_sequence(o, ("rects", i), r, "a rectangle [x_min, x_max, y_min, y_max]")
            if len(r_seq) != 4:
                raise ConfigError(
                    o,
                    ("rects", i),
                    f" = {show_value(r)} must have 4 numbers [x_min, x_max, y_min, y_max], "
                    f"got {len(r_seq)}",
                )
            x0, x1, y0, y1 = (
                float(check_number(o, ("rects", i, j), v, lo=-10 * COORD_MAX, hi=10 * COORD_MAX))
                for j, v in enumerate(r_seq)
            )
            if x0 > x1 or y0 > y1:
                raise ConfigError(
                    o,
                    ("rects", i),
                    f" = {show_value(r)}: need x_min <= x_max and y_min <= y_max "
                    "(order is [x_min, x_max, y_min, y_max])",
                )
            rects.append((x0, x1, y0, y1))
        set_field(self, "rects", tuple(rects))
        polys = []
        what = "a list of polygons (lists of [x, y] vertices)"
        poly_seq = check_sequence(o, "polygons", self.polygons, what)
        if len(poly_seq) > 1_000:
            raise ConfigError(o, "polygons", f" has {len(poly_seq)} polygons: allowed at most 1000")
        for i, p in enumerate(poly_seq):
            p_seq = check_sequence(o, ("polygons", i), p, "a polygon (a list of [x, y] vertices)")
            if len(p_seq) > 1_000:
                raise ConfigError(
                    o,
                    ("polygons", i),
                    f" has {len(p_seq)} vertices: allowed 3 to 1000 per polygon",
                )
            pts = tuple(
                check_point(o, ("polygons", i, j), v, bound=10 * COORD_MAX)
                for j, v in enumerate(p_seq)
            )
            if len(pts) < 3:
                raise ConfigError(
                    o,
                    ("polygons", i),
                    f" = {show_value(p)} has {len(pts)} vertices: a polygon needs at least 3",
                )
            collinear = all(_orient(pts[0], pts[1], q) == 0 for q in pts[2:])
            if collinear:
                raise ConfigError(
                    o,
                    ("polygons", i),
                    f" = {show_value(p)} has zero area (collinear vertices): allowed polygons "
                    "enclose a positive area",
                )
            why = polygon_simplicity_problem(pts)
            if why is not None:
                raise ConfigError(
                    o,
                    ("polygons", i),
                    f" = {show_value(p)} is not a simple polygon: {why}; allowed: vertices in "
                    "order around the boundary, edges meeting only at the vertex two consecutive "
                    "edges share (a self-intersecting 'bow-tie' has no well-defined inside)",
                )
            if abs(_polygon_area(pts)) <= 1e-12:
                raise ConfigError(
                    o,
                    ("polygons", i),
                    f" = {show_value(p)} has zero area (collinear vertices): allowed polygons "
                    "enclose a positive area",
                )
            polys.append(pts)
        set_field(self, "polygons", tuple(polys))
        circles = []
        circ_seq = check_sequence(o, "circles", self.circles, "a list of circles [x, y, r]")
        if len(circ_seq) > 10_000:
            raise ConfigError(o, "circles", f" has {len(circ_seq)} circles: allowed at most 10000")
        for i, c in enumerate(circ_seq):
            c_seq = check_sequence(o, ("circles", i), c, "a circle [x, y, r]")
            if len(c_seq) != 3:
                raise ConfigError(
                    o,
                    ("circles", i),
                    f" = {show_value(c)} must have 3 numbers [x, y, r], got {len(c_seq)}",
                )
            x, y = (
                float(check_number(o, ("circles", i, j), v, lo=-10 * COORD_MAX, hi=10 * COORD_MAX))
                for j, v in enumerate(c_seq[:2])
            )
            r = check_float(o, ("circles", i, 2), c_seq[2], lo=0.0, lo_open=True, hi=LENGTH_MAX)
            circles.append((x, y, r))
        set_field(self, "circles", tuple(circles))
        if self.forest is not None:
            self._check_forest()

    def _check_forest(self) -> None:
        o, f = "map", self.forest
        if not isinstance(f, ForestConfig):
            raise ConfigError(o, "forest", f" must be a ForestConfig, got {f!r}")
        mean = f.expected_count(self)
        (x0, x1), (y0, y1) = f.canvas(self)
        area = (x1 - x0) * (y1 - y0)
        what = (
            f"density = {f.density!r} over the canvas of {area:.6g} m^2 gives {mean:.6g} circles "
            "per map on average"
        )
        if f.count == "fixed":
            need = round(mean)
            if need > f.capacity:
                raise ConfigError(
                    o,
                    ("forest", "capacity"),
                    f' = {f.capacity} is too small: {what} (count = "fixed": always {need}); '
                    f"allowed >= {need}",
                )
            return
        tail = poisson_tail(mean, f.capacity)
        if tail > FOREST_OVERFLOW_MAX:
            need = forest_capacity(mean, multiple=1)
            raise ConfigError(
                o,
                ("forest", "capacity"),
                f" = {f.capacity} is too small: {what}, and a Poisson count exceeds the capacity "
                f"with probability {tail:.2g} (allowed at most {FOREST_OVERFLOW_MAX:g}); allowed "
                f">= {need} (or lower map.forest.density)",
            )

    def contains(self, point: Sequence[float]) -> bool:
        """Whether ``point`` lies in the area (boundary included)."""
        x, y = point
        return self.x_range[0] <= x <= self.x_range[1] and self.y_range[0] <= y <= self.y_range[1]

    def to_dict(self, *, resolved: bool = False) -> dict[str, Any]:
        """Fields as a JSON-ready dictionary (tuples become lists).

        ``circles`` is left out when empty and ``forest`` when None, so a map without them has
        the dictionary (and the scenario the hash) it had before these fields existed. With
        ``resolved`` an unset forest canvas is written as the map's ranges.
        """
        d = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "circles" and not v or f.name == "forest" and v is None:
                continue
            d[f.name] = v.to_dict(self if resolved else None) if f.name == "forest" else plain(v)
        return d


@section("route")
class RouteConfig:
    """A target's route: straight legs ``start -> waypoints... -> end``."""

    start: tuple[float, float] = setting(
        kind="custom", doc="First point ``(x, y)`` (m).", allows="a point inside the map"
    )
    end: tuple[float, float] = setting(
        kind="custom", doc="Last point ``(x, y)`` (m).", allows="a point inside the map"
    )
    waypoints: tuple[tuple[float, float], ...] = setting(
        (),
        kind="custom",
        doc="Intermediate points, in order.",
        allows="points inside the map; consecutive points differ",
    )

    def _check(self) -> None:
        o = "route"
        set_field(self, "start", check_point(o, "start", self.start))
        set_field(self, "end", check_point(o, "end", self.end))
        wps = check_sequence(o, "waypoints", self.waypoints, "a list of points [x, y]")
        set_field(
            self, "waypoints", tuple(check_point(o, ("waypoints", i), w) for i, w in enumerate(wps))
        )
        names: list[FieldPath] = ["start", *(("waypoints", i) for i in range(len(wps))), "end"]
        pts = self.points
        for k in range(1, len(pts)):
            if pts[k] == pts[k - 1]:
                raise ConfigError(
                    o,
                    names[k],
                    f" = {show_value(pts[k])} repeats the previous point: every leg of a route "
                    "must have a positive length",
                )

    @property
    def points(self) -> tuple[tuple[float, float], ...]:
        """All points in order: ``(start, *waypoints, end)``."""
        return (self.start, *self.waypoints, self.end)

    @property
    def length(self) -> float:
        """Total length of the route (m)."""
        p = self.points
        return sum(math.dist(a, b) for a, b in zip(p[:-1], p[1:], strict=True))

    def to_dict(self) -> dict[str, Any]:
        """Fields as a JSON-ready dictionary (tuples become lists)."""
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


@section("truth")
class TruthConfig:
    """How the ground-truth target trajectories are made.

    * ``"route"``: one target per route, walking its legs at a speed drawn from ``speed_range``.
    * ``"levy"``: ``n_targets`` targets doing a Levy walk: flight lengths Pareto-distributed with
      tail index ``levy_exponent``, clipped to ``[levy_min_step, levy_max_step]``, heading
      perturbed by ``N(0, bend^2)`` per flight, speed drawn from ``speed_range``.
    * ``"replay"``: positions read from ``replay_file`` (CSV ``t,target,x,y``), validated here.
    """

    kind: str = setting(
        "route",
        doc='How the targets move: ``"route"`` (one target per route), ``"levy"`` (Levy walks) or '
        '``"replay"`` (positions read from ``replay_file``); ``docs/scenario.md``, "Truth kinds".',
        choices=TRUTH_KINDS,
    )
    routes: tuple[RouteConfig, ...] = setting(
        (),
        kind="custom",
        doc='The routes (``[[truth.routes]]`` tables; required, non-empty, for ``"route"``).',
        allows="a list of routes",
    )
    n_targets: int | None = setting(
        None,
        kind="int",
        optional=True,
        doc='Number of targets. ``"levy"``: required unless routes are given (then it defaults '
        'to their number); ``"route"``/``"replay"``: ``None`` or equal to the number of routes '
        "/ of target ids in the file.",
        lo=1,
        hi=4096,
    )
    speed_range: tuple[float, float] = setting(
        (1.0, 3.0),
        kind="custom",
        doc="``(low, high)`` target speed (m/s).",
        allows="0 < low <= high <= 1e4",
    )
    levy_exponent: float = setting(
        1.5,
        doc="Tail index of the Pareto flight lengths.",
        lo=0.0,
        hi=3.0,
        lo_open=True,
        hi_open=True,
    )
    levy_min_step: float = setting(
        2.0, doc="Shortest flight (m).", lo=0.0, lo_open=True, hi=LENGTH_MAX
    )
    levy_max_step: float = setting(
        60.0, doc="Longest flight (m).", lo=0.0, hi=LENGTH_MAX, allows="in [levy_min_step, 1e6]"
    )
    bend: float = setting(
        0.35,
        doc='Standard deviation of the heading offset per flight (rad) (``"route"`` only: free '
        "Levy flights have uniform headings).",
        lo=0.0,
        hi=100.0,
    )
    truth_seed: int = setting(0, doc="Seed of the truth's random draws.", lo=0, hi=2**31 - 1)
    per_trial: bool = setting(
        False,
        doc="``False``: every trial shares one truth (drawn from ``truth_seed``); ``True``: each "
        "trial draws its own.",
    )
    replay_file: str | None = setting(
        None,
        kind="custom",
        doc='CSV path for ``"replay"`` (relative paths are resolved against the scenario '
        "file's folder by the loader); an error with another ``kind``, which would ignore it.",
        allows='(none), or a file path with kind = "replay"',
    )

    def _check(self) -> None:
        o = "truth"
        routes = check_sequence(o, "routes", self.routes, "a list of RouteConfig")
        for i, r in enumerate(routes):
            if not isinstance(r, RouteConfig):
                raise ConfigError(o, ("routes", i), f" must be a RouteConfig, got {r!r}")
        set_field(self, "routes", routes)
        set_field(
            self,
            "speed_range",
            check_interval(
                o, "speed_range", self.speed_range, strict=False, lo=0.0, bound=SPEED_MAX
            ),
        )
        if self.levy_max_step < self.levy_min_step:
            raise ConfigError(
                o,
                "levy_max_step",
                f" = {self.levy_max_step!r} is below levy_min_step = {self.levy_min_step!r}: "
                "allowed [levy_min_step, inf)",
            )
        if self.replay_file is not None:
            if isinstance(self.replay_file, os.PathLike):
                set_field(self, "replay_file", os.fspath(self.replay_file))
            if not isinstance(self.replay_file, str) or not self.replay_file:
                raise ConfigError(
                    o, "replay_file", f" must be a file path, got {show_value(self.replay_file)}"
                )
        replay = None
        if self.kind != "replay" and self.replay_file is not None:
            raise ConfigError(
                o,
                "replay_file",
                f' = {show_value(self.replay_file)} is only read by truth.kind = "replay" '
                f'(kind is "{self.kind}", which would ignore it): set kind = "replay" or remove '
                "replay_file",
            )
        if self.kind == "route":
            if not routes:
                raise ConfigError(
                    o, "routes", ' is empty: truth.kind = "route" needs at least one route'
                )
            if self.n_targets is not None and self.n_targets != len(routes):
                raise ConfigError(
                    o,
                    "n_targets",
                    f" = {self.n_targets} differs from the number of routes ({len(routes)}): "
                    'for kind "route" leave it out or make it equal',
                )
        elif self.kind == "levy":
            if self.n_targets is None and not routes:
                raise ConfigError(
                    o, "n_targets", ' is required for truth.kind = "levy" (an integer >= 1)'
                )
        else:
            if self.replay_file is None:
                raise ConfigError(
                    o, "replay_file", ' is required for truth.kind = "replay" (a CSV t,target,x,y)'
                )
            try:
                replay = parse_replay(self.replay_file)
            except ValueError as exc:
                raise ConfigError(
                    o, "replay_file", f" = {show_value(self.replay_file)}: {exc}"
                ) from None
            if self.n_targets is not None and self.n_targets != replay.num_targets:
                raise ConfigError(
                    o,
                    "n_targets",
                    f" = {self.n_targets} differs from the {replay.num_targets} target ids in "
                    f"{self.replay_file!r}",
                )
        set_field(self, "_replay", replay)

    @property
    def num_targets(self) -> int:
        """The resolved number of targets."""
        if self.kind == "route":
            return len(self.routes)
        if self.kind == "levy":
            return self.n_targets if self.n_targets is not None else len(self.routes)
        return self.replay_data().num_targets

    def replay_data(self) -> ReplayData:
        """The replayed truth (as read and validated at construction); kind ``"replay"`` only."""
        if self.kind != "replay":
            raise ValueError(f'truth.kind = "{self.kind}" has no replay data')
        return self._replay  # type: ignore[attr-defined]

    def to_dict(self, *, resolved: bool = False) -> dict[str, Any]:
        """Fields as a JSON-ready dictionary.

        With ``resolved``, ``n_targets`` is the resolved count and, for ``"replay"``, the file's
        SHA-256 is added as ``replay_sha256``.
        """
        d: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            d[f.name] = [r.to_dict() for r in v] if f.name == "routes" else plain(v)
        if resolved:
            d["n_targets"] = self.num_targets
            if self.kind == "replay":
                d["replay_sha256"] = self.replay_data().sha256
        return d
