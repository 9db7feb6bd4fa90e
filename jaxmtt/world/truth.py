"""Ground-truth target trajectories: routed Levy walkers, free Levy walkers, replayed CSV tracks.

Three models produce a :class:`~jaxmtt.types.Truth` sampled at the sensing instants
``t_s = s * dt``, ``s = 0, ..., n_steps`` (so ``S = n_steps + 1`` instants including ``t = 0``):

* :func:`route_truth` -- the paper's pedestrians crossing the parking lot: every target walks from
  its start through optional intermediate waypoints to its end point along a smooth, randomly bent
  path made of Levy flights, then stops there (and keeps existing);
* :func:`levy_truth` -- free Levy-walk pedestrians reflected at the map borders;
* :func:`replay_truth` -- trajectories replayed from a CSV file (``t,target,x,y``).

Velocity convention (all models): ``vel[s]`` is the target's velocity *at* instant ``s``, the one
it leaves ``t_s`` with (right-continuous). For :func:`route_truth` the velocity is constant over
each step, so ``pos[s + 1] == pos[s] + vel[s] * dt`` exactly; ``vel[S - 1]`` is the velocity of the
(simulated, not returned) step after the horizon. For :func:`levy_truth` the same holds in every
step that contains no flight change and no reflection. For :func:`replay_truth` it is the slope of
the interpolant on the segment that starts at or before ``t_s``.

The random models are pure functions of a PRNG key (the same key gives the same trajectories),
have static shapes and contain no ``jax.jit``: callers may ``jax.jit`` and ``jax.vmap`` them over
keys to draw many trials in one call. Parameters other than the key must be concrete Python values.
:func:`trial_truth_key` is the rule that maps (experiment seed, trial) to the truth key.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmtt.config.map_truth import MapConfig, TruthConfig
from jaxmtt.config.replay import ReplayData, read_replay_data
from jaxmtt.types import Truth

if TYPE_CHECKING:
    from jaxtyping import Array, Float, Int

__all__ = [
    "generate_truth",
    "levy_truth",
    "pad_routes",
    "read_replay_csv",
    "replay_truth",
    "route_truth",
    "trial_truth_key",
    "truth_key",
    "truncated_pareto",
]

# Tag folded into keys so that truth draws never share a stream with the trial's noise keys.
_TRUTH_TAG = 0x7275
# Near a waypoint the heading lag is at most d / (_APPROACH_K * v) (see route_truth).
_APPROACH_K = 2.0


# --------------------------------------------------------------------------------------------
# Validation helpers (plain Python; everything is checked before anything is traced)
# --------------------------------------------------------------------------------------------


def _check_float(name: str, value: Any, *, lo: float | None = None, lo_open: bool = True) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        interval = f"({lo}, inf)" if lo_open else f"[{lo}, inf)"
        raise ValueError(f"{name} = {value!r} is out of range: allowed {interval}")
    return v


def _check_steps(n_steps: Any) -> int:
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 0:
        raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
    return int(n_steps)


def _check_range(name: str, value: Any, *, positive: bool = False) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a pair (lo, hi), got {value!r}") from exc
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"{name} = {value!r}: need finite lo <= hi")
    if positive and lo <= 0:
        raise ValueError(f"{name} = {value!r}: need 0 < lo <= hi")
    return lo, hi


def _check_levy(exponent: Any, min_step: Any, max_step: Any) -> tuple[float, float, float]:
    a = _check_float("levy_exponent", exponent, lo=0.0)
    lo = _check_float("levy_min_step", min_step, lo=0.0)
    try:
        hi = float(max_step)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"levy_max_step must be a number, got {max_step!r}") from exc
    if not hi >= lo:  # also rejects NaN; +inf means an untruncated Pareto
        raise ValueError(
            f"levy_max_step = {max_step!r} is out of range: allowed [levy_min_step={lo}, inf]"
        )
    return a, lo, hi


def _float_dtype():
    return jnp.result_type(float)


# --------------------------------------------------------------------------------------------
# Flight lengths
# --------------------------------------------------------------------------------------------


def truncated_pareto(
    key: Array,
    shape: Sequence[int] = (),
    *,
    exponent: float = 1.5,
    x_min: float = 2.0,
    x_max: float = 60.0,
    dtype=None,
) -> Float[Array, "..."]:
    """Draw Levy flight lengths from a Pareto law truncated to ``[x_min, x_max)``.

    The density is ``p(l) ∝ l^-(1 + exponent)`` on ``[x_min, x_max)``, i.e. the CDF is

        F(l) = (1 - (x_min / l)^a) / (1 - (x_min / x_max)^a),   a = exponent,

    sampled by inversion: ``l = x_min * (1 - u * (1 - (x_min / x_max)^a))^(-1 / a)`` with
    ``u ~ U[0, 1)``.
    ``x_max = inf`` gives the plain Pareto law, ``x_max = x_min`` the constant ``x_min``.

    Args:
        key: PRNG key.
        shape: Output shape.
        exponent: Tail index ``a > 0`` (the paper's Levy walk; ``1 < a < 2`` is the Levy regime).
        x_min: Minimum flight length (m), > 0.
        x_max: Truncation (m), >= ``x_min`` (may be ``inf``).
        dtype: Floating dtype (default: JAX's default float).

    Returns:
        Flight lengths of shape ``shape``.

    Raises:
        ValueError: If a parameter is out of range.
    """
    a, lo, hi = _check_levy(exponent, x_min, x_max)
    return _inv_pareto(jax.random.uniform(key, tuple(shape), dtype or _float_dtype()), a, lo, hi)


def _inv_pareto(u: Array, a: float, lo: float, hi: float) -> Array:
    """Inverse CDF of the truncated Pareto law at ``u in [0, 1)``."""
    c = 1.0 - (lo / hi) ** a  # (lo / inf) ** a == 0.0
    return lo * (1.0 - u * c) ** (-1.0 / a)


def _std_normal(u: Array) -> Array:
    """Standard normal variates from uniforms (inverse CDF, clipped away from +-1)."""
    eps = jnp.finfo(u.dtype).eps
    return jnp.sqrt(2.0) * jax.scipy.special.erfinv(jnp.clip(2.0 * u - 1.0, -1.0 + eps, 1.0 - eps))


def _uniform_table(key: Array, n: int, dtype) -> Array:
    """All random numbers one target may use, drawn up front in one call: ``u[n + 3, 4]``.

    Row 0 is the first flight, row ``s + 1`` the flight that starts in step ``s`` (if one does),
    columns (length, speed, heading offset, heading); row ``n + 2`` holds the initial position of a
    free walker. One fixed-shape draw (instead of one per step) keeps the un-jitted path fast.
    """
    return jax.random.uniform(key, (n + 3, 4), dtype)


def _wrap(angle: Array) -> Array:
    """Wrap an angle to ``[-pi, pi)``."""
    return jnp.remainder(angle + jnp.pi, 2.0 * jnp.pi) - jnp.pi


# --------------------------------------------------------------------------------------------
# Routed Levy walkers (the paper's pedestrians)
# --------------------------------------------------------------------------------------------


class _RouteState(NamedTuple):
    pos: Array  # [2]
    heading: Array  # [] smoothed heading (rad)
    speed: Array  # [] speed of the current flight (m/s)
    remaining: Array  # [] path length left in the current flight (m)
    offset: Array  # [] heading offset of the current flight (rad, before shrinking)
    wp: Array  # [] int32, index of the waypoint being walked to
    done: Array  # [] bool, arrived at the end point


def pad_routes(routes: Sequence[Sequence[Sequence[float]]]) -> np.ndarray:
    """Stack routes of different lengths into the ``waypoints[K, P, 2]`` array of route_truth.

    Args:
        routes: One list of points per target: start, optional intermediate waypoints, end.

    Returns:
        ``float64`` array ``[K, P, 2]`` with ``P`` the longest route; shorter routes are padded by
        repeating their end point.

    Raises:
        ValueError: If a route has fewer than 2 points, a point is not ``(x, y)`` or not finite.
    """
    if len(routes) == 0:
        raise ValueError("routes must contain at least one route")
    arrays = []
    for i, r in enumerate(routes):
        try:
            a = np.asarray(r, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"routes[{i}] must be a list of (x, y) points") from exc
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
            raise ValueError(f"routes[{i}] must be a list of >= 2 (x, y) points (start ... end)")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"routes[{i}] has non-finite coordinates")
        arrays.append(a)
    p = max(a.shape[0] for a in arrays)
    out = np.empty((len(arrays), p, 2))
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
        out[i, len(a) :] = a[-1]
    return out


def route_truth(
    key: Array,
    waypoints: Float[Array, "K P 2"],
    n_steps: int,
    dt: float,
    *,
    speed_range: tuple[float, float] = (1.0, 3.0),
    levy_exponent: float = 1.5,
    levy_min_step: float = 2.0,
    levy_max_step: float = 60.0,
    bend: float = 0.35,
    turn_time: float = 1.0,
    arrive_radius: float = 1.0,
    approach_dist: float = 10.0,
) -> Truth:
    """Pedestrians walking their routes as bent Levy walks (the paper's parking-lot targets).

    Each target ``k`` starts at ``waypoints[k, 0]`` and walks to ``waypoints[k, 1]``, then to the
    next waypoint, ..., up to its end point ``waypoints[k, -1]``. Its motion is a sequence of
    *flights*: a flight has a length ``l ~ truncated Pareto(levy_exponent, levy_min_step,
    levy_max_step)`` (see :func:`truncated_pareto`), a speed ``v ~ U(speed_range)`` and a heading
    offset ``o ~ N(0, bend^2)``. During a flight, at each instant the target aims at

        psi_des = bearing(pos -> waypoint) + o * min(1, d / approach_dist),   d = |waypoint - pos|,

    so the offset bends the path while the waypoint is far and vanishes as it gets close (the
    target really arrives). The walked heading follows the aim through a first-order lag,

        psi <- psi + (1 - exp(-dt / tau)) * wrap(psi_des - psi),   tau = min(turn_time, d / (2 v)),

    so heading changes between flights are smoothed over about ``turn_time`` seconds: away from
    waypoints a step turns by at most ``(1 - exp(-dt / turn_time)) * 180`` degrees (33 degrees at
    ``dt = 0.2`` s). Within ``2 v turn_time`` of the waypoint the lag shortens to ``d / (2 v)``:
    a lag ``tau`` lets a walker circle a point at radius ``2 v tau / pi``, so with
    ``tau <= d / (2 v)`` no such orbit fits at distance ``d`` and the walker spirals in instead of
    circling its waypoint forever (with the plain lag, fast walkers did). The turns stay small
    because the aim is nearly reached by then (measured at ``dt = 0.2`` s over 500 draws: at most
    about 23 degrees per step on the paper's parking routes, 48 degrees on a zig-zag of waypoints
    3 m apart at 3 m/s; a coarse ``dt`` turns more per step).

    The target then moves ``v * dt`` along ``psi``; a new flight starts at the first instant at
    which the current one's length has been walked (flights end on the step grid, so a walked
    flight is up to one step, ``v * dt``, longer than its drawn length). A waypoint counts as
    reached when the step's segment passes within ``arrive_radius`` of it; the next one is then
    targeted. On reaching the end point the target stops at the point of its last step closest to
    the end point (so it ends within ``arrive_radius`` of it; that last step is shorter, the only
    "slow-down") and stays there with zero velocity, still existing. Padding points equal to the
    end point are not visited again; a route whose start equals its end is a standing target.

    Implemented as a ``lax.scan`` over ``n_steps + 1`` steps of a one-target step, vmapped over
    targets; every target has its own key (``jax.random.split(key, K)``).

    Args:
        key: PRNG key.
        waypoints: ``[K, P, 2]``: start, optional intermediate waypoints, end point; ``P >= 2``;
            routes with fewer points are padded by repeating the end point (see :func:`pad_routes`).
        n_steps: Number of steps; the truth has ``S = n_steps + 1`` instants ``s * dt``.
        dt: Sensing interval (s), > 0.
        speed_range: ``(v_min, v_max)`` of the flights' speeds (m/s), ``0 < v_min <= v_max``.
        levy_exponent: Tail index of the flight lengths, > 0.
        levy_min_step: Minimum flight length (m), > 0.
        levy_max_step: Truncation of the flight lengths (m), >= ``levy_min_step``.
        bend: Standard deviation of the flights' heading offsets (rad), >= 0.
        turn_time: Time constant of the heading smoothing away from waypoints (s), > 0.
        arrive_radius: Distance at which a waypoint counts as reached (m), > 0.
        approach_dist: Distance below which the heading offset shrinks linearly to 0 (m), > 0.

    Returns:
        :class:`~jaxmtt.types.Truth` with ``pos``, ``vel`` of shape ``[S, K, 2]`` and ``exists``
        all ``True``; ``vel[s] = (pos[s + 1] - pos[s]) / dt`` (velocity at and after instant ``s``).

    Raises:
        ValueError: If a parameter is out of range or ``waypoints`` has the wrong shape.
    """
    n = _check_steps(n_steps)
    dt = _check_float("dt", dt, lo=0.0)
    v_lo, v_hi = _check_range("speed_range", speed_range, positive=True)
    a, l_lo, l_hi = _check_levy(levy_exponent, levy_min_step, levy_max_step)
    bend = _check_float("bend", bend, lo=0.0, lo_open=False)
    turn_time = _check_float("turn_time", turn_time, lo=0.0)
    arrive_radius = _check_float("arrive_radius", arrive_radius, lo=0.0)
    approach_dist = _check_float("approach_dist", approach_dist, lo=0.0)
    dtype = _float_dtype()
    wps = jnp.asarray(waypoints, dtype)
    if wps.ndim != 3 or wps.shape[-1] != 2 or wps.shape[1] < 2:
        raise ValueError(f"waypoints must have shape [K, P >= 2, 2], got {tuple(wps.shape)}")

    def draw(k):
        u = _uniform_table(k, n, dtype)[: n + 2]
        length = _inv_pareto(u[:, 0], a, l_lo, l_hi)
        speed = v_lo + (v_hi - v_lo) * u[:, 1]
        offset = bend * _std_normal(u[:, 2])
        return length, speed, offset

    def aim(pos, target, offset):
        delta = target - pos
        d = jnp.sqrt(jnp.sum(delta**2))
        bearing = jnp.arctan2(delta[1], delta[0])
        return bearing + offset * jnp.minimum(1.0, d / approach_dist), delta, d

    def one_target(k, w):
        # Index of the first point of the trailing block equal to the end point: reaching it ends
        # the walk (padding is never visited). 0 means start == end: a standing target.
        at_end = jnp.all(w == w[-1], axis=-1)
        tail = jnp.flip(jnp.cumprod(jnp.flip(at_end).astype(jnp.int32))).astype(bool)
        last = jnp.argmax(tail).astype(jnp.int32)
        flights = draw(k)
        heading, _, _ = aim(w[0], w[1], flights[2][0])
        state = _RouteState(
            pos=w[0],
            heading=heading,
            speed=flights[1][0],
            remaining=flights[0][0],
            offset=flights[2][0],
            wp=jnp.asarray(1, jnp.int32),
            done=last == 0,
        )

        def step(st: _RouteState, flight):
            new_flight = st.remaining <= 0.0
            length, speed, offset = flight
            speed = jnp.where(new_flight, speed, st.speed)
            offset = jnp.where(new_flight, offset, st.offset)
            remaining = jnp.where(new_flight, length, st.remaining)
            target = w[st.wp]
            desired, delta, d = aim(st.pos, target, offset)
            # Near the waypoint the lag shortens to d / (2 v): no orbit of radius d can form.
            tau = jnp.minimum(turn_time, jnp.maximum(d, 1e-6) / (_APPROACH_K * speed))
            gain = 1.0 - jnp.exp(-dt / tau)
            heading = _wrap(st.heading + gain * _wrap(desired - st.heading))
            u = jnp.stack([jnp.cos(heading), jnp.sin(heading)])
            ell = speed * dt
            # Closest point of this step's segment to the waypoint.
            frac = jnp.clip(jnp.dot(delta, u) / ell, 0.0, 1.0)
            closest = st.pos + (frac * ell) * u
            reached = jnp.sum((target - closest) ** 2) <= arrive_radius**2
            final = reached & (st.wp >= last)
            new_pos = jnp.where(final, closest, st.pos + ell * u)
            new_pos = jnp.where(st.done, st.pos, new_pos)
            vel = (new_pos - st.pos) / dt
            new = _RouteState(
                pos=new_pos,
                heading=heading,
                speed=speed,
                remaining=remaining - ell,
                offset=offset,
                wp=jnp.where(reached & ~final & ~st.done, st.wp + 1, st.wp),
                done=st.done | final,
            )
            return new, (st.pos, vel)

        _, (pos, vel) = jax.lax.scan(step, state, tuple(f[1:] for f in flights))
        return pos, vel

    keys = jax.random.split(key, wps.shape[0])
    pos, vel = jax.vmap(one_target, out_axes=1)(keys, wps)
    exists = jnp.ones(pos.shape[:2], bool)
    return Truth(pos=pos, vel=vel, exists=exists)


# --------------------------------------------------------------------------------------------
# Free Levy walkers
# --------------------------------------------------------------------------------------------


class _LevyState(NamedTuple):
    pos: Array  # [2]
    direction: Array  # [2] unit vector of the current flight
    speed: Array  # []
    remaining: Array  # [] path length left in the current flight


def levy_truth(
    key: Array,
    n_targets: int,
    n_steps: int,
    dt: float,
    *,
    x_range: tuple[float, float],
    y_range: tuple[float, float],
    speed_range: tuple[float, float] = (1.0, 3.0),
    levy_exponent: float = 1.5,
    levy_min_step: float = 2.0,
    levy_max_step: float = 60.0,
) -> Truth:
    """Free Levy-walk pedestrians inside a rectangular map, reflected at its borders.

    Each target starts uniformly in ``x_range x y_range`` and walks a sequence of straight flights:
    heading ``~ U[-pi, pi)``, length ``~ truncated Pareto(levy_exponent, levy_min_step,
    levy_max_step)`` (see :func:`truncated_pareto`), speed ``~ U(speed_range)``. A flight ending
    inside a step is completed exactly and the next flight uses the rest of the step, so the walked
    flight lengths follow the truncated Pareto law exactly (at most one flight change per step:
    if ``levy_min_step < v_max * dt`` a very short flight may last up to a step longer). The first
    flight starts at ``t = 0`` with a fresh length. A target crossing a border is reflected:
    position mirrored into the map and the velocity component normal to the border negated
    (the flight continues with its remaining length). The map should be wider than ``v_max * dt``.

    Args:
        key: PRNG key.
        n_targets: Number of targets ``K >= 1``.
        n_steps: Number of steps; ``S = n_steps + 1`` instants.
        dt: Sensing interval (s), > 0.
        x_range: ``(x_min, x_max)`` of the map (m).
        y_range: ``(y_min, y_max)`` of the map (m).
        speed_range: ``(v_min, v_max)`` (m/s), ``0 < v_min <= v_max``.
        levy_exponent: Tail index of the flight lengths, > 0.
        levy_min_step: Minimum flight length (m), > 0.
        levy_max_step: Truncation of the flight lengths (m), >= ``levy_min_step``.

    Returns:
        :class:`~jaxmtt.types.Truth`; ``vel[s]`` is the flight velocity at instant ``s`` (after any
        reflection), so ``|vel| in speed_range`` always and ``pos[s + 1] = pos[s] + vel[s] * dt``
        in every step without a flight change or reflection; ``exists`` is all ``True``.

    Raises:
        ValueError: If a parameter is out of range.
    """
    if isinstance(n_targets, bool) or not isinstance(n_targets, int | np.integer) or n_targets < 1:
        raise ValueError(f"n_targets must be an integer >= 1, got {n_targets!r}")
    n = _check_steps(n_steps)
    dt = _check_float("dt", dt, lo=0.0)
    x_lo, x_hi = _check_range("x_range", x_range)
    y_lo, y_hi = _check_range("y_range", y_range)
    if x_hi <= x_lo or y_hi <= y_lo:
        raise ValueError(f"x_range = {x_range!r}, y_range = {y_range!r}: need lo < hi")
    v_lo, v_hi = _check_range("speed_range", speed_range, positive=True)
    a, l_lo, l_hi = _check_levy(levy_exponent, levy_min_step, levy_max_step)
    dtype = _float_dtype()
    box_lo = jnp.asarray([x_lo, y_lo], dtype)
    box_hi = jnp.asarray([x_hi, y_hi], dtype)

    def draw(k):
        table = _uniform_table(k, n, dtype)
        u = table[: n + 2]
        length = _inv_pareto(u[:, 0], a, l_lo, l_hi)
        speed = v_lo + (v_hi - v_lo) * u[:, 1]
        psi = jnp.pi * (2.0 * u[:, 3] - 1.0)
        pos0 = box_lo + (box_hi - box_lo) * table[n + 2, :2]
        return pos0, (length, speed, jnp.stack([jnp.cos(psi), jnp.sin(psi)], axis=-1))

    def reflect(pos, direction):
        below, above = pos < box_lo, pos > box_hi
        pos = jnp.where(below, 2.0 * box_lo - pos, jnp.where(above, 2.0 * box_hi - pos, pos))
        direction = jnp.where(below | above, -direction, direction)
        return jnp.clip(pos, box_lo, box_hi), direction

    def one_target(k):
        pos0, flights = draw(k)
        state = _LevyState(pos0, flights[2][0], flights[1][0], flights[0][0])

        def step(st: _LevyState, flight):
            ell = st.speed * dt
            ends = st.remaining < ell
            first = jnp.clip(st.remaining, 0.0, ell)  # walked on the current flight
            p1 = st.pos + first * st.direction
            length, speed, direction = flight
            second = speed * (dt - first / st.speed)  # walked on the new flight
            pos = jnp.where(ends, p1 + second * direction, p1)
            direction = jnp.where(ends, direction, st.direction)
            pos, direction = reflect(pos, direction)
            new = _LevyState(
                pos=pos,
                direction=direction,
                speed=jnp.where(ends, speed, st.speed),
                remaining=jnp.where(ends, length - second, st.remaining - ell),
            )
            return new, (st.pos, st.speed * st.direction)

        _, (pos, vel) = jax.lax.scan(step, state, tuple(f[1:] for f in flights))
        return pos, vel

    pos, vel = jax.vmap(one_target, out_axes=1)(jax.random.split(key, int(n_targets)))
    return Truth(pos=pos, vel=vel, exists=jnp.ones(pos.shape[:2], bool))


# --------------------------------------------------------------------------------------------
# Replayed trajectories
# --------------------------------------------------------------------------------------------


def read_replay_csv(path: str | os.PathLike) -> dict[int, np.ndarray]:
    """Read and validate a replay CSV file with columns ``t,target,x,y``, grouped by target.

    The parsing and every check are those of :func:`jaxmtt.config.read_replay_data` (one parser
    for the scenario loader and for the trajectories): a header naming at least ``t``,
    ``target``, ``x``, ``y`` in any order (other columns ignored), blank lines skipped, numeric
    finite values, integer target ids >= 0, ``t >= 0``, no repeated ``(t, target)``, and at
    least two rows per target. Rows of one target may come in any order; they are sorted by time.

    Args:
        path: The CSV file.

    Returns:
        ``{target id: float64 array [n, 3] of (t, x, y) rows sorted by t}``, ids ascending.

    Raises:
        ValueError: Naming the file (and the line, where there is one) and the problem.
    """
    return _by_target(read_replay_data(path))


def _by_target(data: ReplayData) -> dict[int, np.ndarray]:
    out: dict[int, np.ndarray] = {}
    for k in np.unique(data.target).tolist():
        sel = data.target == k
        rows = np.column_stack([data.t[sel], data.xy[sel]]).astype(np.float64)
        out[int(k)] = rows[np.argsort(rows[:, 0], kind="stable")]
    return out


def replay_truth(csv_path: str | os.PathLike | ReplayData, n_steps: int, dt: float) -> Truth:
    """Replay trajectories (a CSV file, :func:`read_replay_csv`) at the sensing instants.

    Targets are ordered by ascending id (target index ``k`` = rank of its id). Target ``k`` exists
    at instant ``t_s = s * dt`` iff ``t_first <= t_s <= t_last`` (its first and last time stamps,
    with a relative tolerance of ``1e-9``); its position there is the linear interpolation of its
    rows, and its velocity the slope of the interpolating segment starting at or before ``t_s``
    (the last segment at ``t_last``). Where a target does not exist its position is held at the
    nearest stamp (finite, to be masked) and its velocity is 0. Rows after the horizon are ignored;
    a target outside the horizon is kept with ``exists`` all ``False``.

    Loading is plain numpy at call time (the file is read once, also under ``jax.jit``, where the
    result becomes a constant). A scenario passes the :class:`~jaxmtt.config.ReplayData` its
    :class:`~jaxmtt.config.TruthConfig` read when it was built (:func:`generate_truth`), so the
    file is not read again and the trajectories come from the bytes the configuration hashed.

    Args:
        csv_path: The CSV file, or its rows as read by :func:`jaxmtt.config.read_replay_data`.
        n_steps: Number of steps; ``S = n_steps + 1`` instants.
        dt: Sensing interval (s), > 0.

    Returns:
        :class:`~jaxmtt.types.Truth` as ``jnp`` arrays (default float dtype).

    Raises:
        ValueError: If the file is invalid (see :func:`read_replay_csv`) or a parameter is out of
            range.
    """
    n = _check_steps(n_steps)
    dt = _check_float("dt", dt, lo=0.0)
    data = _by_target(csv_path) if isinstance(csv_path, ReplayData) else read_replay_csv(csv_path)
    t = np.arange(n + 1) * dt
    k_n = len(data)
    pos = np.zeros((n + 1, k_n, 2))
    vel = np.zeros((n + 1, k_n, 2))
    exists = np.zeros((n + 1, k_n), bool)
    for k, arr in enumerate(data.values()):
        ts, xy = arr[:, 0], arr[:, 1:]
        tol = 1e-9 * max(1.0, float(np.max(np.abs(ts))), float(t[-1]))
        exists[:, k] = (t >= ts[0] - tol) & (t <= ts[-1] + tol)
        tc = np.clip(t, ts[0], ts[-1])
        pos[:, k, 0] = np.interp(tc, ts, xy[:, 0])
        pos[:, k, 1] = np.interp(tc, ts, xy[:, 1])
        seg = np.clip(np.searchsorted(ts, t + tol, side="right") - 1, 0, len(ts) - 2)
        slope = (xy[seg + 1] - xy[seg]) / (ts[seg + 1] - ts[seg])[:, None]
        vel[:, k] = np.where(exists[:, k, None], slope, 0.0)
    dtype = _float_dtype()
    return Truth(
        pos=jnp.asarray(pos, dtype), vel=jnp.asarray(vel, dtype), exists=jnp.asarray(exists)
    )


# --------------------------------------------------------------------------------------------
# Configuration adapter and the per-trial key rule
# --------------------------------------------------------------------------------------------


def trial_truth_key(
    seed: int, trial: int | Int[Array, ""], truth_seed: int, per_trial: bool
) -> Array:
    """The PRNG key of the ground truth of trial ``trial``.

    Rule: by default (``per_trial=False``) every trial of an experiment walks the *same* targets,
    drawn once from ``truth_seed`` -- as in the paper, where the 50 trials differ in sensor noise
    and planning only -- so the key is ``fold_in(PRNGKey(truth_seed), TAG)`` whatever ``seed`` and
    ``trial`` are. With ``per_trial=True`` the truth is redrawn per trial from
    ``fold_in(fold_in(PRNGKey(seed), trial), TAG)``; ``fold_in(PRNGKey(seed), trial)`` is the
    trial's own key (:func:`jaxmtt.sim.closed_loop.trial_key`) and the tag keeps the truth's
    stream apart from the trial's noise streams.

    Args:
        seed: Experiment seed (used only when ``per_trial``).
        trial: Trial index; may be a traced integer (vmap over trials).
        truth_seed: Seed of the shared truth (used only when not ``per_trial``).
        per_trial: Whether every trial gets its own truth (static Python bool).

    Returns:
        A PRNG key (raw ``uint32[2]``, like ``jax.random.PRNGKey``).
    """
    if per_trial:
        return truth_key(jax.random.fold_in(jax.random.PRNGKey(seed), trial), truth_seed, True)
    key = truth_key(None, truth_seed, False)
    # Broadcast over a batched trial index so that vmap over trials stays well defined.
    return key if isinstance(trial, int) else jnp.broadcast_to(key, jnp.shape(trial) + key.shape)


def truth_key(trial_key: Array | None, truth_seed: int, per_trial: bool) -> Array:
    """The truth key of the trial whose key is ``trial_key`` (the :func:`trial_truth_key` rule).

    ``fold_in(trial_key, TAG)`` with ``per_trial``, else ``fold_in(PRNGKey(truth_seed), TAG)``
    (``trial_key`` unused, may be None): everything a trial draws derives from its key.
    """
    if per_trial:
        if trial_key is None:
            raise ValueError("a per-trial truth (truth.per_trial = true) needs the trial's key")
        return jax.random.fold_in(trial_key, _TRUTH_TAG)
    return jax.random.fold_in(jax.random.PRNGKey(truth_seed), _TRUTH_TAG)


def generate_truth(
    key: Array, truth_cfg: TruthConfig, map_cfg: MapConfig, n_steps: int, dt: float
) -> Truth:
    """Ground truth from the scenario's validated truth and map configuration (a dispatcher).

    * ``truth_cfg.kind = "route"``: :func:`route_truth` on ``truth_cfg.routes`` (their points
      padded to one length, :func:`pad_routes`), with ``bend``;
    * ``"levy"``: :func:`levy_truth` with ``truth_cfg.num_targets`` walkers in
      ``map_cfg.x_range x map_cfg.y_range`` (``bend`` is not used: free flights have uniform
      headings);
    * ``"replay"``: :func:`replay_truth` of the rows ``truth_cfg`` read and checked when it was
      built (``key`` unused; the file is not read again);

    with ``speed_range``, ``levy_exponent``, ``levy_min_step`` and ``levy_max_step``. The
    configuration checked every field and their consistency; nothing is checked again here.

    Args:
        key: Truth key (see :func:`trial_truth_key`).
        truth_cfg: The scenario's :class:`~jaxmtt.config.TruthConfig`.
        map_cfg: Its :class:`~jaxmtt.config.MapConfig` (ranges used by ``"levy"``).
        n_steps: Number of steps; ``S = n_steps + 1`` instants.
        dt: Sensing interval (s).

    Returns:
        The :class:`~jaxmtt.types.Truth`.
    """
    levy = dict(
        speed_range=truth_cfg.speed_range,
        levy_exponent=truth_cfg.levy_exponent,
        levy_min_step=truth_cfg.levy_min_step,
        levy_max_step=truth_cfg.levy_max_step,
    )
    if truth_cfg.kind == "route":
        points = [r.points for r in truth_cfg.routes]
        return route_truth(key, pad_routes(points), n_steps, dt, bend=truth_cfg.bend, **levy)
    if truth_cfg.kind == "levy":
        return levy_truth(
            key,
            truth_cfg.num_targets,
            n_steps,
            dt,
            x_range=map_cfg.x_range,
            y_range=map_cfg.y_range,
            **levy,
        )
    return replay_truth(truth_cfg.replay_data(), n_steps, dt)
