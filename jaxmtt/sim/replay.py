"""Step into a finished trial, and run the tracker on your own detections.

* :func:`state_at` — the :class:`~jaxmtt.fleet.FleetState` on which the policy decided at the
  end of an epoch, rebuilt from a trial (a trial file's arrays or a
  :class:`~jaxmtt.sim.closed_loop.TrialResult`), so that a policy, the Q-value or the DE can be
  called on it directly; :func:`decision_key` is the key the closed loop gave that decision;
  :func:`trial_params` the :class:`~jaxmtt.fleet.FleetParams` of the trial (with a
  ``map.forest``, the trial's own map, read from its ``map_circles``).
* :func:`pad_scans` and :func:`track_scans` — a sequence of measurement arrays (one per scan,
  any number of rows) in, one agent's track tables after every scan out.

Indexing: epoch ``e`` (0-based) covers sensing instants ``e * m + 1 .. (e + 1) * m`` with ``m``
sensing steps per epoch; its decision is made at instant ``(e + 1) * m`` (time ``(e + 1)``
periods) on the state after that epoch's last scan and consensus, and commands the velocities of
epoch ``e + 1`` (``control[e + 1]`` in the trial). Agents are indexed from 0 (UAV ``i + 1``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxmtt.fleet import FleetState, fleet_params
from jaxmtt.types import AgentState, Scan, TrackTable

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

    from jaxmtt.config import Scenario

_TABLE_FIELDS = TrackTable._fields


def _arrays(result: Any) -> dict[str, Any]:
    if isinstance(result, Mapping):
        return dict(result)
    from jaxmtt.sim.closed_loop import result_arrays

    return result_arrays(result)


def state_at(result: Mapping[str, np.ndarray] | Any, epoch: int) -> FleetState:
    """The fleet state on which the policy decided at the end of ``epoch``.

    Args:
        result: One trial: the arrays of a trial file (``Results.trial(policy, k)``) or a
            :class:`~jaxmtt.sim.closed_loop.TrialResult` returned by ``simulate``.
        epoch: Epoch index ``0 <= epoch < E`` (negative counts from the end).

    Returns:
        The :class:`~jaxmtt.fleet.FleetState`: agent positions and headings at the epoch's last
        sensing instant, velocities and ``control`` = the command of that epoch, the stored
        post-consensus track tables. ``next_label`` (not stored) is a counter past every label
        the fleet holds (labels are ``counter * n + agent``); decisions do not read it. With
        an undetected-target map, every agent gets the fleet's cellwise minimum of the maps
        (``search_map``: a trial file does not keep each agent's map).

    Raises:
        ValueError: ``epoch`` out of range, or arrays that are not a trial's.
    """
    a = _arrays(result)
    missing = [k for k in ("agent_pos", "agent_theta", "control") if k not in a]
    missing += [f"tracks_{f}" for f in _TABLE_FIELDS if f"tracks_{f}" not in a]
    if missing:
        raise ValueError(f"not a trial's arrays: {', '.join(missing)} missing")
    E = int(np.shape(a["control"])[0])
    if not -E <= epoch < E:
        raise ValueError(f"epoch = {epoch}: the trial has epochs 0 .. {E - 1}")
    e = epoch % E
    S = int(np.shape(a["agent_pos"])[0])
    steps = (S - 1) // E
    s = (e + 1) * steps
    control = jnp.asarray(a["control"][e])
    dtype = control.dtype
    tables = TrackTable(*(jnp.asarray(a[f"tracks_{f}"][e]) for f in _TABLE_FIELDS))
    agents = AgentState(
        pos=jnp.asarray(a["agent_pos"][s], dtype),
        theta=jnp.asarray(a["agent_theta"][s], dtype),
        vel=control,
    )
    n = tables.label.shape[0]
    counter = jnp.maximum(jnp.max(tables.label), -1) // n + 1  # label = counter * n + agent
    next_label = jnp.full((n,), counter, jnp.int32)
    maps = None
    if "search_map" in a:  # the file keeps the fleet's cellwise minimum, not each agent's map
        fleet_min = jnp.asarray(a["search_map"][e], dtype)
        maps = jnp.broadcast_to(fleet_min, (n, *fleet_min.shape))
    return FleetState(
        agents=agents, tables=tables, next_label=next_label, control=control, search=maps
    )


def trial_params(scenario: Scenario, result: Mapping[str, np.ndarray] | Any, dtype=None):
    """The fleet parameters a trial ran with: ``fleet_params`` with the trial's map.

    For a scenario with a ``map.forest`` the trial's random circles (its ``map_circles``) join
    the map's own occlusion; otherwise this is ``fleet_params(scenario, dtype)``.

    Args:
        scenario: The scenario the trial ran on.
        result: The trial's arrays (a trial file's) or its ``TrialResult``.
        dtype: Floating dtype (default: that of the trial's ``control``).

    Raises:
        ValueError: A forest scenario and a trial without ``map_circles``.
    """
    a = _arrays(result)
    dtype = dtype or jnp.asarray(a["control"]).dtype
    circles = a.get("map_circles")
    if scenario.map.forest is None:
        circles = None
    elif circles is None:
        raise ValueError(
            f"the trial has no map_circles, but scenario {scenario.name!r} draws a random "
            "forest per trial (a trial of another scenario?)"
        )
    return fleet_params(
        scenario, dtype, map_circles=None if circles is None else jnp.asarray(circles)
    )


def decision_key(seed: int, trial: int, epoch: int, epochs: int) -> jax.Array:
    """The key the closed loop passed to the policy at the end of ``epoch`` of a trial.

    ``simulate`` splits the trial key (``trial_key(seed, trial)``) into one key per epoch and
    each of those into (sensing, policy); this is the policy's half. Calling the policy on
    :func:`state_at` with this key repeats the trial's decision.
    """
    from jaxmtt.sim.closed_loop import trial_key

    k = jax.random.split(trial_key(seed, trial), epochs)[epoch]
    return jax.random.split(k)[1]


def pad_scans(
    measurements: Sequence[Float[np.ndarray, "m 2"]], max_meas: int
) -> tuple[Float[np.ndarray, "S M 2"], Bool[np.ndarray, "S M"]]:
    """Pad a sequence of measurement arrays (one ``[m_s, 2]`` per scan) to ``[S, M, 2]``.

    Args:
        measurements: Position measurements of each scan (x, y in m); an empty scan is
            ``np.zeros((0, 2))``.
        max_meas: Measurement slots ``M`` (``scenario.tracker.max_meas``).

    Returns:
        ``(z, valid)``, padding rows zero and invalid.

    Raises:
        ValueError: A scan is not ``[m, 2]`` or has more than ``max_meas`` rows.
    """
    S = len(measurements)
    z = np.zeros((S, max_meas, 2), np.float32)
    valid = np.zeros((S, max_meas), bool)
    for s, m in enumerate(measurements):
        m = np.asarray(m, np.float32).reshape(-1, 2) if np.size(m) else np.zeros((0, 2))
        if len(m) > max_meas:
            raise ValueError(
                f"scan {s} has {len(m)} measurements; tracker.max_meas = {max_meas} slots"
            )
        z[s, : len(m)] = m
        valid[s, : len(m)] = True
    return z, valid


def track_scans(
    scenario: Scenario,
    z: Float[Array, "S M 2"],
    valid: Bool[Array, "S M"],
    sensor_pos: Float[Array, "S 2"],
    *,
    agent: int = 0,
    map_circles: Float[Array, "C 3"] | None = None,
) -> TrackTable:
    """Run one agent's tracker (``tracker_step``) over a sequence of scans; no consensus.

    The tracker is the closed loop's (predict, gate, JPDA, M-of-N confirmation and deletion,
    birth): the scenario gives its settings (``[tracker]``), the sensing step ``sim.dt``
    between scans, the target motion model, the camera of ``agents[agent]`` (its FoV and
    noise model ``R(alpha, r0)`` at ``sensor_pos``) and the occlusion map (tracks predicted in
    it or outside the FoV do not count a miss).

    Args:
        scenario: The scenario (static).
        z: Measurements ``[S, M, 2]`` (:func:`pad_scans`), ``M = tracker.max_meas``.
        valid: Which rows are measurements ``[S, M]``.
        sensor_pos: The camera's position at each scan ``[S, 2]``.
        agent: Index of the agent whose camera is used (0-based).
        map_circles: The random circles of the map (a trial's ``map_circles``): required for a
            scenario with a ``map.forest``, not allowed otherwise (:func:`fleet_params`).

    Returns:
        The track table after every scan, leading axis ``[S]`` (``mean [S, T, 4]``, ``status
        [S, T]``, ``label [S, T]``, ...). Pure; jit it at the call site
        (``jax.jit(track_scans, static_argnums=0)``).
    """
    from jaxmtt.tracks.management import empty_table
    from jaxmtt.tracks.tracker import tracker_step

    tr = scenario.tracker
    z = jnp.asarray(z)
    dtype = z.dtype if jnp.issubdtype(z.dtype, jnp.floating) else jnp.float32
    params = fleet_params(scenario, dtype, map_circles=map_circles)
    cam = jax.tree.map(lambda x: x[agent], params.cams)
    n = len(scenario.agents)

    def step(carry, xs):
        table, label = carry
        zs, vs, pos = xs
        table, label, _ = tracker_step(
            table,
            label,
            Scan(zs.astype(dtype), vs),
            pos.astype(dtype),
            cam,
            params.occ,
            params.F,
            params.Q,
            agent_id=agent,
            n_agents=n,
            cfg=tr,
        )
        return (table, label), table

    table0 = empty_table(tr.max_tracks, tr.window, dtype)
    _, tables = jax.lax.scan(
        step,
        (table0, jnp.zeros((), jnp.int32)),
        (z, jnp.asarray(valid, bool), jnp.asarray(sensor_pos)),
    )
    return tables
