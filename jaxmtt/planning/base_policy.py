"""The paper's base policy: proximal tracking of the most uncertain track.

For agent ``i`` (the paper's eqs. 12-13): among its CONFIRMED tracks whose estimated position lies
within ``d0`` of the agent, pick the one with the largest uncertainty, i.e. the smallest trace of
the information matrix ``tr(Omega) = tr(P^-1)``, and fly toward it at speed ``v0``.

Two deliberate departures from the printed formula, both settings:

* **Sign.** Eq. 13 reads ``v0 (s - x) / |s - x|``, which points *away* from the track (the agent
  would flee the target it wants to observe). The text says "move towards", so the default is
  ``sign = "toward"``: ``v0 (x - s) / |x - s|``. ``sign = "paper"`` reproduces the printed formula.
* **No overshoot.** The speed is ``min(v0, |x - s| / period)``, so that over one control period
  the agent stops on top of the track instead of flying past it (a pure ``v0`` command would
  oscillate around a slow target).

Two settings cover what the paper leaves open, the agent with nothing within ``d0``:

* ``search`` (``planner.search``): ``"uncertain"`` (default) flies toward the most uncertain
  eligible track *anywhere* in the agent's picture (a coasting track the fleet has lost sight of,
  say); ``"none"`` hovers, as the authors' code does.
* ``coverage`` (``planner.coverage``, closed loop only): with no track at all, ``"hover"``
  (default), ``"bounce"``: fly straight at ``v0`` and reflect off the map's borders (shrunk by
  half the FoV so the camera stays over the map), like a billiard ball, from a heading that
  differs per agent (:func:`coverage_velocity`), or ``"lawnmower"``: sweep the agent's own
  region of the map row by row (:func:`lawnmower_velocity`). The imagined base policy inside
  the Q-value needs no coverage: with an empty belief every candidate has the same Q.

So with ``search = "uncertain"`` an agent never hovers while its picture holds a track.

``search = "map"`` (with the undetected-target map of ``[search]``, ``docs/search.md``): with no
track within ``d0``, fly toward the cell of the agent's map with the most detectable mass per
period of flight, ``lambda_c * open_c / (1 + d_c / (v0 tau))`` (:func:`choose_cell`), and, where
the map holds no detectable mass, as ``"uncertain"``. The rollouts imagine the same rule on
their window of the map.

The rule is written once, as broadcastable entry-level functions that both :func:`base_velocity`
(one agent; the closed loop, and vmapped by the reference Q-value) and the planner's fused Q
kernel (``jaxmtt.planning.fused``, every agent, track and batch member at once) call:
:func:`choose_track` (which track) and :func:`base_speed` (how fast, signed). The velocity is
:func:`base_velocity_entries` in the kernel; :func:`base_velocity` rounds its unit vector its own
way (see there), because published float32 results depend on both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxmtt.config.choices import BASE_POLICY_SIGNS, SEARCH
from jaxmtt.types import CONFIRMED, TrackTable
from jaxmtt.utils.linalg import psd_inv

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

#: ``planner.base_policy_sign`` choices (defined once in :mod:`jaxmtt.config.choices`, like
#: ``SEARCH``).
SIGNS = BASE_POLICY_SIGNS


def check_sign(sign: str) -> None:
    """Validate the base-policy sign setting."""
    if sign not in SIGNS:
        raise ValueError(f"base_policy_sign = {sign!r} is not allowed: choose one of {list(SIGNS)}")


def base_velocity(
    agent_pos: Float[Array, "2"],
    track_pos: Float[Array, "T 2"],
    info_trace: Float[Array, " T"],
    eligible: Bool[Array, " T"],
    *,
    v0: float | Float[Array, ""],
    d0: float | Float[Array, ""],
    period: float,
    sign: str = "toward",
    search: str = "uncertain",
) -> Float[Array, "2"]:
    """Base-policy velocity of one agent from track positions and information traces.

    Args:
        agent_pos: The agent's position.
        track_pos: Estimated track positions.
        info_trace: ``tr(Omega)`` of each track (smaller = more uncertain).
        eligible: Tracks the agent may choose (its confirmed tracks).
        v0: Base speed (m/s).
        d0: Radius within which tracks are considered (m).
        period: Control period (s), for the no-overshoot speed limit.
        sign: ``"toward"`` (default) or ``"paper"`` (the printed, reversed formula).
        search: ``"uncertain"``: with no eligible track within ``d0``, the most uncertain
            eligible track anywhere; ``"none"``: hover then.

    Returns:
        The commanded velocity ``[2]`` (zero when no track qualifies).
    """
    check_sign(sign)
    d = track_pos - agent_pos
    dist = jnp.sqrt(jnp.sum(d * d, axis=-1))
    t_star, has = choose_track(dist, info_trace, eligible, d0, search)
    dist_t = dist[t_star]
    # the unit vector as one vector division (a rounding of its own, see base_velocity_entries)
    direction = d[t_star] / jnp.where(dist_t > 0, dist_t, 1.0)
    speed = base_speed(dist_t, v0, period, sign)
    return jnp.where(has & (dist_t > 0), speed * direction, 0.0)


def choose_track(
    dist: Float[Array, "*lead T *batch"],
    info_trace: Float[Array, "*lead T *batch"],
    eligible: Bool[Array, "*lead T *batch"],
    d0: float | Float[Array, "..."],
    search: str,
    axis: int | None = None,
) -> tuple[Int[Array, "*lead *batch"], Bool[Array, "*lead *batch"]]:
    """The base policy's track (broadcasting over every axis but the track ``axis``).

    Among the eligible tracks within ``d0``, the one with the smallest ``tr(Omega)``; with none
    there, ``search = "uncertain"`` takes the eligible tracks anywhere, ``"none"`` none.
    ``axis = None``: the arrays are ``[T]`` (one agent, :func:`base_velocity`; written as
    whole-array reductions, the program the closed loop's published results were computed with).

    Returns:
        ``(index, has)``: the chosen track along ``axis`` and whether there is one.

    Raises:
        ValueError: If ``search`` is not one of :data:`SEARCH`.
    """
    ok = eligible & (dist <= d0)
    if search == "uncertain":
        ok = jnp.where(jnp.any(ok, axis=axis, keepdims=axis is not None), ok, eligible)
    elif search != "none":
        raise ValueError(f"search = {search!r} is not allowed: choose one of {list(SEARCH)}")
    big = jnp.asarray(jnp.finfo(info_trace.dtype).max, info_trace.dtype)
    return jnp.argmin(jnp.where(ok, info_trace, big), axis=axis), jnp.any(ok, axis=axis)


def choose_cell(
    dx: Float[Array, "*lead C *batch"],
    dy: Float[Array, "*lead C *batch"],
    detectable: Float[Array, "*lead C *batch"],
    v0: float | Float[Array, "..."],
    period: float,
    axis: int | None = None,
) -> tuple[Int[Array, "*lead *batch"], Bool[Array, "*lead *batch"]]:
    """The map cell the base policy flies to (broadcasting over every axis but ``axis``).

    The largest ``detectable / (1 + d / (v0 period))``: the detectable mass (``lambda * open``)
    per control period of flight to the cell centre ``d = |(dx, dy)|`` away (ties: the lower
    index). ``has``: some cell holds detectable mass.
    """
    dist = jnp.sqrt(dx * dx + dy * dy)
    score = detectable / (1.0 + dist / (v0 * period))
    # argmax as two plain reductions (the best score, then the lowest index holding it): XLA
    # CPU runs jnp.argmax's (value, index) reduction as a scalar loop, 8x slower here
    ax = 0 if axis is None else axis
    if axis is None:
        score = score.ravel()
    best = jnp.max(score, axis=ax, keepdims=True)
    iota = jax.lax.broadcasted_iota(jnp.int32, score.shape, ax)
    idx = jnp.min(jnp.where(score == best, iota, score.shape[ax]), axis=ax)
    return idx, jnp.squeeze(best, ax) > 0


def map_target_offset(
    agent_pos: Float[Array, "2"],
    track_pos: Float[Array, "T 2"],
    info_trace: Float[Array, " T"],
    eligible: Bool[Array, " T"],
    cell_x: Float[Array, " C"],
    cell_y: Float[Array, " C"],
    detectable: Float[Array, " C"],
    *,
    v0: float | Float[Array, ""],
    d0: float | Float[Array, ""],
    period: float,
) -> tuple[Float[Array, ""], Float[Array, ""], Bool[Array, ""]]:
    """``search = "map"`` for one agent: the offset ``(dx, dy)`` to fly along and ``has``.

    A track within ``d0`` (the most uncertain), else the cell of :func:`choose_cell`, else the
    most uncertain track anywhere.
    """
    d = track_pos - agent_pos
    dist = jnp.sqrt(jnp.sum(d * d, axis=-1))
    # "uncertain" picks the near track when there is one, else any: one choice serves both
    t, has_any = choose_track(dist, info_trace, eligible, d0, "uncertain")
    has_near = jnp.any(eligible & (dist <= d0))
    cdx, cdy = cell_x - agent_pos[0], cell_y - agent_pos[1]
    c, has_cell = choose_cell(cdx, cdy, detectable, v0, period)
    to_cell = has_cell & ~has_near
    dx = jnp.where(to_cell, cdx[c], d[t, 0])
    dy = jnp.where(to_cell, cdy[c], d[t, 1])
    return dx, dy, has_near | has_cell | has_any


def base_speed(
    dist: Float[Array, "..."], v0: float | Float[Array, "..."], period: float, sign: str
) -> Float[Array, "..."]:
    """The signed base speed toward a track ``dist`` away (broadcasting).

    ``"toward"``: ``min(v0, dist / period)`` (no overshoot); ``"paper"``: ``-v0`` (the printed,
    reversed formula).
    """
    if sign == "paper":
        return -jnp.broadcast_to(jnp.asarray(v0, dist.dtype), jnp.shape(dist))
    return jnp.minimum(v0, dist / period)


def base_velocity_entries(
    dx: Float[Array, "..."],
    dy: Float[Array, "..."],
    dist: Float[Array, "..."],
    has: Bool[Array, "..."],
    v0: float | Float[Array, "..."],
    period: float,
    sign: str,
) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """The base velocity toward the chosen track at ``(dx, dy)``, ``dist`` away (broadcasting).

    ``base_speed * (dx, dy) / dist``, zero where there is no track (``has`` false) or the agent
    is on it, rounded as the fused Q kernel computes it: ``speed * dx * (1 / dist)``.
    :func:`base_velocity` (the closed loop's base policy) divides the offset vector by ``dist``
    instead, a rounding of its own; both are kept because published float32 results depend on
    each (a test checks that they agree to rounding).
    """
    speed = base_speed(dist, v0, period, sign)
    inv = 1.0 / jnp.where(dist > 0, dist, 1.0)
    go = has & (dist > 0)
    return jnp.where(go, speed * dx * inv, 0.0), jnp.where(go, speed * dy * inv, 0.0)


def info_traces(table: TrackTable) -> Float[Array, " T"]:
    """``tr(P^-1)`` of every slot (finite filler for empty slots)."""
    return jax.vmap(lambda P: jnp.trace(psd_inv(P)))(table.cov)


def coverage_velocity(
    agent_pos: Float[Array, "2"],
    agent_vel: Float[Array, "2"],
    heading0: Float[Array, ""],
    fov: Float[Array, ""],
    *,
    bounds: Float[Array, "4"],
    v0: float | Float[Array, ""],
    period: float,
) -> Float[Array, "2"]:
    """The ``"bounce"`` coverage pattern: straight at ``v0``, reflected off the map's borders.

    The direction is the agent's current velocity (``heading0`` when it hovers); a component is
    reversed when one control period would carry the agent past the border of the map shrunk by
    half the FoV (``bounds = (x_min, x_max, y_min, y_max)``; a map narrower than the FoV shrinks
    to its centre line). Stateless: the velocity carries the pattern from one epoch to the next.
    """
    speed = jnp.sqrt(jnp.sum(agent_vel * agent_vel))
    unit0 = jnp.stack([jnp.cos(heading0), jnp.sin(heading0)]).astype(agent_pos.dtype)
    unit = jnp.where(speed > 0, agent_vel / jnp.where(speed > 0, speed, 1.0), unit0)
    v = v0 * unit
    half = 0.5 * fov
    lo = jnp.stack([bounds[0], bounds[2]]) + half
    hi = jnp.stack([bounds[1], bounds[3]]) - half
    mid = 0.5 * (jnp.stack([bounds[0], bounds[2]]) + jnp.stack([bounds[1], bounds[3]]))
    lo, hi = jnp.minimum(lo, mid), jnp.maximum(hi, mid)
    nxt = agent_pos + period * v
    flip = ((nxt > hi) & (v > 0)) | ((nxt < lo) & (v < 0))
    return jnp.where(flip, -v, v)


def lawnmower_rows(
    region: Float[Array, "4"], fov: Float[Array, ""]
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """The lawnmower's rows in a region: their number ``R`` and height ``h / R``.

    ``R`` is the smallest *even* number of equal rows no taller than the FoV side,
    ``2 ceil(h / (2 fov))`` (at least 2), so that a camera flown along a row's centre sees the
    whole row and the last row ends on the side where the first begins (see
    :func:`lawnmower_velocity`).
    """
    h = jnp.maximum(region[3] - region[2], 0.0)
    rows = jnp.maximum(2.0 * jnp.ceil(h / (2.0 * fov)), 2.0)
    return rows, h / rows


def lawnmower_velocity(
    agent_pos: Float[Array, "2"],
    region: Float[Array, "4"],
    fov: Float[Array, ""],
    *,
    v0: float | Float[Array, ""],
    period: float,
) -> Float[Array, "2"]:
    """The ``"lawnmower"`` coverage pattern: a boustrophedon sweep of the agent's own region.

    The region ``(x0, x1, y0, y1)`` (:func:`jaxmtt.fleet.sweep_regions`) is cut into ``R``
    rows of height ``hr = (y1 - y0) / R <= fov`` (:func:`lawnmower_rows`); the agent is in row
    ``r = floor((y - y0) / hr)`` (clipped to ``[0, R - 1]``), whose centre is
    ``y0 + (r + 1/2) hr``. Its camera's centre sweeps ``x`` between the region's borders shrunk
    by half the FoV, ``[xl, xh] = [x0 + fov/2, x1 - fov/2]`` (a region narrower than the FoV
    shrinks to its centre line). From the position alone (stateless, like ``"bounce"``):

    * **Sweep.** On the row's centre line (within ``1e-3 v0 period``) even rows fly ``+x``, odd
      rows ``-x``, at speed ``v0`` (``y`` held on the line by a component
      ``(y_c - y) / period``); the step that would pass the row's end is shortened to end on
      it. Off the line the agent first flies along ``y`` onto it (no overshoot), so that no
      corner of a row is cut.
    * **Next row.** On the row's end (``xh`` for even rows, ``xl`` for odd ones; within
      ``1e-3 v0 period``), fly ``+y`` toward the next row's centre (no overshoot); once in the
      next row, sweep it.
    * **Back to row 0.** ``R`` is even, so the last row ends at ``xl``: from there fly ``-x``
      into the return lane ``x_L = (x0 + xl) / 2`` (left of every row's sweep, inside the
      region) and, in the lane (``x < (x_L + xl) / 2``) above row 0, toward row 0's start
      ``(x_L, y_c(0))``; in row 0 the sweep takes over.

    The speed is at most ``v0``; from a start inside the region the agent stays inside it (the
    camera's view reaches up to half the FoV beyond it). A region narrower than ``2 v0 period``
    beyond the FoV degenerates (every point is a row's end: the agent climbs the rows and
    returns down the lane).

    Args:
        agent_pos: The agent's position.
        region: Its sweep region ``(x0, x1, y0, y1)``.
        fov: Its camera's FoV side (m).
        v0: Its speed (m/s).
        period: The control period (s).

    Returns:
        The commanded velocity ``[2]``.
    """
    dtype = agent_pos.dtype
    x, y = agent_pos[0], agent_pos[1]
    x0, x1, y0 = region[0], region[1], region[2]
    v0 = jnp.asarray(v0, dtype)
    rows, hr = lawnmower_rows(region, fov)
    r = jnp.clip(jnp.floor((y - y0) / jnp.where(hr > 0, hr, 1.0)), 0.0, rows - 1.0)
    yc = y0 + (r + 0.5) * hr
    half, xm = 0.5 * fov, 0.5 * (x0 + x1)
    xl, xh = jnp.minimum(x0 + half, xm), jnp.maximum(x1 - half, xm)
    x_lane = 0.5 * (x0 + xl)
    even = jnp.mod(r, 2.0) == 0
    step = v0 * period
    # sweep: on the row's centre line along the row toward its end; off it, onto it first
    tol = 1e-3 * step
    vy = jnp.clip((yc - y) / period, -v0, v0)
    rest = jnp.where(even, xh - x, x - xl)  # distance left to the row's end
    vx_free = jnp.sqrt(jnp.maximum(v0 * v0 - vy * vy, 0.0))
    vx = jnp.where(even, 1.0, -1.0) * jnp.minimum(vx_free, jnp.maximum(rest, 0.0) / period)
    sweep = jnp.stack([jnp.where(jnp.abs(yc - y) <= tol, vx, 0.0), vy])
    # next row: straight up to its centre
    up = jnp.stack([jnp.zeros((), dtype), jnp.minimum(v0, (yc + hr - y) / period)])
    # the last row's end: into the return lane
    to_lane = jnp.stack([-jnp.minimum(v0, jnp.maximum(x - x_lane, 0.0) / period), 0.0 * x])
    # in the lane above row 0: toward row 0's start
    d = jnp.stack([x_lane - x, y0 + 0.5 * hr - y])
    dist = jnp.sqrt(jnp.sum(d * d))
    down = d * (jnp.minimum(v0, dist / period) / jnp.where(dist > 0, dist, 1.0))
    at_end = rest <= tol
    last = r >= rows - 1.0
    in_lane = x < 0.5 * (x_lane + xl)
    v = jnp.where(at_end, jnp.where(last, to_lane, up), sweep)
    return jnp.where(in_lane & (r > 0), down, v).astype(dtype)


def base_policy(
    agent_pos: Float[Array, "2"],
    table: TrackTable,
    *,
    v0: float | Float[Array, ""],
    d0: float | Float[Array, ""],
    period: float,
    sign: str = "toward",
    search: str = "uncertain",
    cells: tuple[Array, Array, Array] | None = None,
) -> Float[Array, "2"]:
    """:func:`base_velocity` on an agent's (post-consensus) track table.

    ``search = "map"`` needs ``cells = (cell_x, cell_y, detectable)`` of the agent's map
    (:func:`map_target_offset`); without ``cells`` it is ``"uncertain"``.
    """
    if search == "map":
        if cells is None:
            search = "uncertain"
        else:
            dx, dy, has = map_target_offset(
                agent_pos,
                table.mean[:, :2],
                info_traces(table),
                table.status == CONFIRMED,
                *cells,
                v0=v0,
                d0=d0,
                period=period,
            )
            dist = jnp.sqrt(dx * dx + dy * dy)
            return jnp.stack(base_velocity_entries(dx, dy, dist, has, v0, period, sign))
    return base_velocity(
        agent_pos,
        table.mean[:, :2],
        info_traces(table),
        table.status == CONFIRMED,
        v0=v0,
        d0=d0,
        period=period,
        sign=sign,
        search=search,
    )
