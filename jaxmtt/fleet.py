"""The fleet as arrays: parameters derived from a scenario, and the state at a decision.

Shared by the closed loop (`jaxmtt.sim`) and the planner (`jaxmtt.planning`), which both see the
fleet through these two pytrees.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from jaxmtt.consensus import (
    COMMS_TAG,
    cap_degree,
    consensus,
    dropout_active,
    link_losses,
    proximity_graph,
)
from jaxmtt.filters.jpda import gate_threshold
from jaxmtt.models.motion import ncv_matrices
from jaxmtt.search.map import (
    SearchGrid,
    fuse_maps,
    look_map,
    prior_per_cell,
    return_lost,
    search_grid,
)
from jaxmtt.sensors.camera import CameraParams, measure
from jaxmtt.tracks.management import active_slots, empty_table, gather_slots, scatter_slots
from jaxmtt.tracks.tracker import tracker_step
from jaxmtt.types import EMPTY, AgentState, TrackTable
from jaxmtt.world.occlusion import OcclusionMap, map_occlusion, with_circles

if TYPE_CHECKING:
    from jaxtyping import Array, Float, Int

    from jaxmtt.config import Scenario


class FleetParams(NamedTuple):
    """Array-valued parameters of the fleet and the world, derived from a Scenario.

    Attributes:
        cams: Stacked camera parameters ``[n]``.
        v_max: Maximum speeds ``[n]``.
        v0: Base-policy speeds ``[n]``.
        d0: Base-policy radii ``[n]``.
        occ: Occlusion map.
        F: Target transition matrix over one sensing step.
        Q: Target process noise over one sensing step.
        bounds: The map ``(x_min, x_max, y_min, y_max)`` (for the coverage pattern).
        search: The undetected-target map's grid (``None`` without ``[search]`` cells).
        regions: Every agent's sweep region ``[n, 4]``, rows ``(x0, x1, y0, y1)``, for the
            lawnmower coverage (:func:`sweep_regions`; ``None``: the whole map, ``bounds``).
    """

    cams: CameraParams
    v_max: Float[Array, " n"]
    v0: Float[Array, " n"]
    d0: Float[Array, " n"]
    occ: OcclusionMap
    F: Float[Array, "4 4"]
    Q: Float[Array, "4 4"]
    bounds: Float[Array, "4"]
    search: SearchGrid | None = None
    regions: Float[Array, "n 4"] | None = None


def sweep_regions(starts: Float[Array, "n 2"], bounds: Float[Array, "4"]) -> Float[Array, "n 4"]:
    """Every agent's sweep region from the agents' starts: the rectangle of its own start.

    For each axis, agent ``i``'s region runs from the midpoint to the nearest other start
    below it to the midpoint to the nearest start above it (or to the map's border where
    there is none), counting only the starts that lie more along that axis than across it
    (``|dy| < |dx|`` for the x limits, ``|dx| < |dy|`` for the y limits: the 45-degree cones
    to the sides and above and below). The result is clipped to the map.

    For starts on a regular grid (any spacing per axis, the starts at the cell centres: the
    ``swarm`` built-in's 6 x 4 over 400 x 300 m) the regions are exactly the grid's cells: the
    nearest start in a side cone is the next one in the row (or one with the same offset along
    the axis). For irregular starts the rectangles follow the same rule but need not tile the
    map: they can overlap or leave gaps (they are not a Voronoi partition), and two agents
    that start on the same point get the same region. Plain ``jnp`` on the starts and the map
    (both may be traced numbers, :mod:`jaxmtt.numbers`).

    Args:
        starts: The agents' start positions.
        bounds: The map ``(x_min, x_max, y_min, y_max)``.

    Returns:
        The regions ``[n, 4]``, rows ``(x0, x1, y0, y1)``.
    """
    starts = jnp.asarray(starts)
    bounds = jnp.asarray(bounds, starts.dtype)
    d = starts[None, :, :] - starts[:, None, :]  # [i, j, axis]: start j seen from start i
    ad = jnp.abs(d)
    mid = 0.5 * (starts[None, :, :] + starts[:, None, :])
    limits = []
    for axis in (0, 1):
        cone = ad[..., 1 - axis] < ad[..., axis]  # more along this axis than across it
        lo_b, hi_b = bounds[2 * axis], bounds[2 * axis + 1]
        below = cone & (d[..., axis] < 0)
        above = cone & (d[..., axis] > 0)
        lo = jnp.max(jnp.where(below, mid[..., axis], lo_b), axis=1)
        hi = jnp.min(jnp.where(above, mid[..., axis], hi_b), axis=1)
        limits += [jnp.clip(lo, lo_b, hi_b), jnp.clip(hi, lo_b, hi_b)]
    return jnp.stack(limits, axis=-1)


class FleetState(NamedTuple):
    """Everything the fleet knows and does at a decision instant.

    Attributes:
        agents: Agent states, stacked ``[n]``.
        tables: Post-consensus track tables, stacked ``[n]``.
        next_label: Per-agent label counters ``[n]``.
        control: Velocities commanded for the current epoch ``[n, 2]``.
        search: Every agent's undetected-target map ``[n, Gy, Gx]`` (``None`` without one).
    """

    agents: AgentState
    tables: TrackTable
    next_label: Int[Array, " n"]
    control: Float[Array, "n 2"]
    search: Float[Array, "n Gy Gx"] | None = None


#: A policy maps ``(key, fleet_state, params)`` to velocities ``[n, 2]``.
Policy = Callable[[jax.Array, FleetState, FleetParams], jax.Array]


def fleet_params(
    scenario: Scenario, dtype=jnp.float32, *, map_circles: Float[Array, "C 3"] | None = None
) -> FleetParams:
    """Build the array parameters of a scenario (plain numpy maths, no tracing).

    Args:
        scenario: The scenario.
        dtype: Floating dtype of the parameters.
        map_circles: The trial's random circles ``[C, 3]`` (rows ``(x, y, r)``, ``r = 0``
            unused), appended to the map's own occlusion: required when the scenario has a
            ``map.forest``, whose circles every trial draws anew
            (:func:`jaxmtt.world.forest.forest_circles`; a trial file's ``map_circles``).

    Raises:
        ValueError: A forest scenario without ``map_circles``, or ``map_circles`` for a
            scenario without a forest.
    """
    agents = scenario.agents
    F, Q = ncv_matrices(scenario.sim.dt, scenario.target_sigma_a)
    occ = map_occlusion(scenario.map)
    forest = getattr(scenario.map, "forest", None)
    if (forest is None) != (map_circles is None):
        raise ValueError(
            f"scenario {scenario.name!r} has a random forest (map.forest): pass the trial's "
            "circles, map_circles = forest_circles(forest_key(trial_key), scenario.map) "
            "(jaxmtt.world.forest) or a trial file's map_circles"
            if forest is not None
            else f"map_circles given, but scenario {scenario.name!r} has no map.forest"
        )
    if map_circles is not None:
        occ = with_circles(occ, map_circles)
    occ = OcclusionMap(
        occ.rects.astype(dtype), occ.polys.astype(dtype), jnp.asarray(occ.circles, dtype)
    )
    bounds = jnp.asarray([*scenario.map.x_range, *scenario.map.y_range], dtype)
    starts = jnp.asarray([a.start for a in agents], dtype)
    return FleetParams(
        cams=CameraParams(
            fov=jnp.asarray([a.sensor.fov for a in agents], dtype),
            alpha=jnp.asarray([a.sensor.alpha for a in agents], dtype),
            r0=jnp.asarray([a.sensor.r0 for a in agents], dtype),
        ),
        v_max=jnp.asarray([a.v_max for a in agents], dtype),
        v0=jnp.asarray([a.v0 for a in agents], dtype),
        d0=jnp.asarray([a.base_radius for a in agents], dtype),
        occ=occ,
        F=jnp.asarray(F, dtype),
        Q=jnp.asarray(Q, dtype),
        bounds=bounds,
        search=search_grid(scenario, occ, dtype),
        regions=sweep_regions(starts, bounds),
    )


def initial_state(scenario: Scenario, dtype=jnp.float32) -> FleetState:
    """All agents hovering at their starts with empty track tables."""
    n = len(scenario.agents)
    tr = scenario.tracker
    one = empty_table(tr.max_tracks, tr.window, dtype)
    tables = jax.tree.map(lambda a: jnp.broadcast_to(a, (n, *a.shape)), one)
    starts = jnp.asarray([a.start for a in scenario.agents], dtype)
    agents = AgentState(pos=starts, theta=jnp.zeros((n,), dtype), vel=jnp.zeros((n, 2), dtype))
    sc = scenario.search
    maps = None
    if sc.enabled:
        prior = jnp.asarray(prior_per_cell(scenario), dtype)
        maps = jnp.full((n, sc.cells_y, sc.cells_x), prior, dtype)
    return FleetState(
        agents=agents,
        tables=tables,
        next_label=jnp.zeros((n,), jnp.int32),
        control=jnp.zeros((n, 2), dtype),
        search=maps,
    )


def observe_track_fuse(
    key: jax.Array,
    tables: TrackTable,
    next_label: Int[Array, " n"],
    agent_pos: Float[Array, "n 2"],
    target_pos: Float[Array, "K 2"],
    target_visible: jax.Array,
    params: FleetParams,
    scenario: Scenario,
    F: Float[Array, "4 4"],
    Q: Float[Array, "4 4"],
    *,
    time: Float[Array, ""] | None = None,
    maps: Float[Array, "n Gy Gx"] | None = None,
) -> tuple[TrackTable, Int[Array, " n"], Float[Array, "n Gy Gx"] | None]:
    """One scan of the whole fleet: every camera measures, every tracker steps, then consensus.

    The closed loop's "sense, track, fuse" (``F, Q`` over a sensing step). The planner's
    ``tracker`` fidelity imagines it with :mod:`jaxmtt.planning.imagined` instead.

    Communication faults (``consensus.p_loss``, ``dropout``, ``max_tracks_per_message``;
    ``docs/consensus.md``) apply when ``time`` is given (the closed loop): the agents out of the
    network at ``time`` have no link, the links that work in each iteration are drawn from
    ``fold_in(key, COMMS_TAG)`` (only when ``p_loss`` is set, so the scan's other draws are
    unchanged), and each message carries at most ``max_tracks_per_message`` tracks. Without
    ``time`` the network is fault-free.

    Args:
        key: Key of this scan's noise (split over agents).
        tables: Fleet track tables (stacked ``[n]``).
        next_label: Per-agent label counters.
        agent_pos: Camera positions at the scan.
        target_pos: Target positions.
        target_visible: Targets that exist and are not occluded.
        params: Fleet parameters.
        scenario: Static configuration (simulated sensing, tracker, consensus settings).
        F: Target transition matrix of the tracker's prediction.
        Q: Target process noise of the tracker's prediction.
        time: Time of the scan (s), for the communication faults; ``None``: no faults.
        maps: Every agent's undetected-target map (``params.search`` is its grid), or
            ``None``: each camera's look updates its agent's map, a deleted confirmed track
            returns its target to it (``search.lost``), and the maps are fused with the
            tracks over the same links (``search.fusion``; ``docs/search.md``).

    Returns:
        ``(tables, next_label, maps)`` after the trackers and the consensus (``maps`` None
        when none was given).
    """
    n = agent_pos.shape[0]
    sim, tr, cs = scenario.sim, scenario.tracker, scenario.consensus
    scans, _, _ = jax.vmap(
        partial(
            measure,
            p_d=sim.p_d,
            max_meas=tr.max_meas,
            noise_scale=sim.noise_scale,
            clutter_rate=sim.clutter_rate,
            pack=tr.meas_overflow == "drop",
        ),
        in_axes=(0, 0, None, None, 0),
    )(jax.random.split(key, n), agent_pos, target_pos, target_visible, params.cams)
    adj = links = None
    capacity = 0
    if cs.iterations > 0:
        active = None
        if time is not None and cs.faults:
            if cs.dropout:
                active = dropout_active(time, cs.dropout, n)
            if not (isinstance(cs.p_loss, float) and cs.p_loss == 0.0):  # static 0: no draw
                comms_key = jax.random.fold_in(key, COMMS_TAG)
                links = link_losses(comms_key, n, cs.iterations, cs.p_loss)
            capacity = cs.max_tracks_per_message
        adj = proximity_graph(agent_pos, cs.comm_range, active)
        if cs.max_neighbours:
            adj = cap_degree(adj, cs.max_neighbours, agent_pos)

    before = tables
    tables, next_label, _ = jax.vmap(
        partial(tracker_step, n_agents=n, cfg=tr), in_axes=(0, 0, 0, 0, 0, None, None, None)
    )(tables, next_label, scans, agent_pos, params.cams, params.occ, F, Q, agent_id=jnp.arange(n))
    grid = params.search
    if maps is not None:
        maps = jax.vmap(look_map, in_axes=(0, None, 0, 0))(maps, grid, agent_pos, params.cams.fov)
    if cs.iterations > 0:

        def fuse(tabs, slots):
            return consensus(
                tabs,
                adj,
                iterations=cs.iterations,
                weights=cs.weights,
                gate=gate_threshold(cs.gate_prob, dim=2),
                tentative_blocks_adoption=True,
                links=links,
                max_tracks_per_message=capacity,
                max_neighbours=cs.max_neighbours,
                slots=slots,
            )

        tables = on_active_slots(fuse, tables)
        if maps is not None:
            maps = fuse_maps(
                maps,
                adj,
                iterations=cs.iterations,
                rule=scenario.search.fusion,
                weights=cs.weights,
                links=links,
            )
    if maps is not None and scenario.search.lost == "return":
        maps = jax.vmap(return_lost, in_axes=(0, None, 0, 0))(maps, grid, before, tables)
    return tables, next_label, maps


#: Table sizes that the fleet's consensus may run on instead of the whole table
#: (``tracker.max_tracks`` slots): :func:`on_active_slots` uses the smallest one that holds
#: every agent's occupied slots plus a free one. Only sizes up to two thirds of the table are
#: used. Each size is one more copy of the consensus in the trial program (about 3-6 s more
#: compile on the 2-core CPU): a swarm trial's agents hold at most 27 tracks (base and
#: agent-by-agent, trial 0), 16 saves 0.4 s of a trial, so two sizes (benchmarks/README.md).
ACTIVE_SLOT_TIERS = (32, 64)


def slot_tiers(max_tracks: int) -> tuple[int, ...]:
    """The sizes of :data:`ACTIVE_SLOT_TIERS` that a table of ``max_tracks`` slots uses."""
    return tuple(k for k in ACTIVE_SLOT_TIERS if 3 * k <= 2 * max_tracks)


def on_active_slots(
    step: Callable[[TrackTable, tuple | None], TrackTable], tables: TrackTable
) -> TrackTable:
    """``step(tables, None)`` (the consensus), run on the tables' active slots when they are few.

    The consensus' cost grows with the track slots (its track-to-track association as ``T^2``
    per neighbour and iteration), but a large table (the ``swarm``'s 96 slots) is mostly
    EMPTY. When every agent has fewer than ``k`` occupied slots (``k`` the smallest size of
    :func:`slot_tiers` that fits), ``step`` runs on ``k`` slots per agent: the occupied ones
    and the first EMPTY ones (:func:`jaxmtt.tracks.management.active_slots`), with
    ``slots = (index, T)`` (:func:`jaxmtt.consensus.consensus`), and its result is written back
    into those slots. Every slot's computation is the full table's: the EMPTY slots left out
    stay EMPTY in the full step too, unless an adoption needed one of them, which can only
    happen when the selection has no EMPTY slot left after the step; then the next size (or the
    whole table) is run instead. So the result is the full step's, bit for bit (tested), at a
    fraction of its cost.

    One ``lax.switch`` per attempt inside a ``lax.while_loop`` (under ``vmap``, e.g.
    ``--batch``, every size is computed and selected).
    """
    tiers = slot_tiers(tables.status.shape[-1])
    if not tiers:
        return step(tables, None)
    t_cap = tables.status.shape[-1]

    def at(k):
        def run():
            index = active_slots(tables.status, k)
            part = step(gather_slots(tables, index), (index, t_cap))
            room = jnp.all(jnp.any(part.status == EMPTY, axis=-1))
            return scatter_slots(tables, index, part), room

        return run

    def whole():
        return step(tables, None), jnp.asarray(True)

    branches = [at(k) for k in tiers] + [whole]
    n_occ = jnp.max(jnp.sum(tables.status != EMPTY, axis=-1))
    first = sum((n_occ >= k).astype(jnp.int32) for k in tiers)  # the first k > n_occ

    def attempt(s):
        tabs, ok = lax.switch(s[0], branches)
        return s[0] + 1, tabs, ok

    _, tables, _ = lax.while_loop(lambda s: ~s[2], attempt, (first, tables, jnp.asarray(False)))
    return tables
