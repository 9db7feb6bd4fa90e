"""Closed-loop simulation of the fleet: truth, cameras, trackers, consensus, policy.

One *epoch* is one control period made of ``sim.steps_per_epoch`` sensing steps (5 at 5 Hz for the
paper's 1 Hz control). Each sensing step:

1. the targets move (the truth is generated for the whole trial up front, from a key);
2. the agents move for ``dt`` with the velocity commanded at the start of the epoch;
3. each camera measures the targets that exist, lie in its FoV and are not occluded;
4. each agent runs its tracker (predict, gate, JPDA, track management, birth);
5. consensus of information with the neighbours (``consensus.iterations`` = L iterations),
   under the scenario's communication faults if it has any (``docs/consensus.md``).

At the end of the epoch the fleet's tracking error is scored by OSPA and the policy picks the
velocities for the next epoch. A whole trial is one ``lax.scan`` over epochs (each a ``lax.scan``
over sensing steps) inside one ``jax.jit``, compiled once per configuration (the scenario, the
policy and the OSPA settings are static; the trial key is the only argument).

Scores: ``ospa[e, i]`` is OSPA(c, p) between agent ``i``'s CONFIRMED track positions and the
positions of the targets that exist, after the last sensing step of epoch ``e``; the *fleet*
figure is the mean over agents, ``ospa_fleet[e] = mean_i ospa[e, i]`` (every agent holds its own
picture of all targets after consensus, so this is the average quality of the agents' pictures,
not the quality of a union of tracks).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmtt.fleet import (
    FleetParams,
    FleetState,
    Policy,
    fleet_params,
    initial_state,
    observe_track_fuse,
)
from jaxmtt.metrics.ospa import ospa
from jaxmtt.models.motion import agent_step
from jaxmtt.search.map import predict_map
from jaxmtt.types import CONFIRMED, TrackTable, Truth
from jaxmtt.world.forest import forest_circles, forest_key
from jaxmtt.world.occlusion import occluded_batch
from jaxmtt.world.truth import generate_truth, truth_key

if TYPE_CHECKING:
    from jaxtyping import Array, Float, Int

    from jaxmtt.config import Scenario


class TrialResult(NamedTuple):
    """Arrays of one closed-loop trial (``E`` epochs, ``S = E * steps + 1`` sensing instants).

    Attributes:
        truth: Ground truth at every sensing instant.
        agent_pos: Agent positions ``[S, n, 2]``.
        agent_theta: Agent headings ``[S, n]``.
        control: Velocity commanded for each epoch ``[E, n, 2]``.
        tables: Every agent's track table at the end of each epoch (leading axes ``[E, n]``).
        ospa: Per-agent OSPA at the end of each epoch ``[E, n]``.
        ospa_fleet: Fleet OSPA = mean over agents ``[E]``.
        n_confirmed: Confirmed tracks per agent at the end of each epoch ``[E, n]``.
        map_circles: The trial's random circles ``[C, 3]``, rows ``(x, y, r)`` with ``r = 0``
            for unused slots, for a scenario with a ``map.forest`` (drawn from the trial's key,
            :func:`jaxmtt.world.forest.forest_key`); ``None`` (and no such array in the trial
            file) otherwise.
        search_mass: With an undetected-target map (``[search]``), every agent's expected
            number of undetected targets ``sum_cells lambda`` at the end of each epoch
            ``[E, n]``; ``None`` (no such array in the trial file) otherwise.
        search_map: With a map, the cellwise minimum over the agents of ``lambda`` at the
            end of each epoch ``[E, Gy, Gx]`` (row = y cell); ``None`` otherwise.
    """

    truth: Truth
    agent_pos: Float[Array, "S n 2"]
    agent_theta: Float[Array, "S n"]
    control: Float[Array, "E n 2"]
    tables: TrackTable
    ospa: Float[Array, "E n"]
    ospa_fleet: Float[Array, " E"]
    n_confirmed: Int[Array, "E n"]
    map_circles: Float[Array, "C 3"] | None = None
    search_mass: Float[Array, "E n"] | None = None
    search_map: Float[Array, "E Gy Gx"] | None = None


def sensing_step(
    key: jax.Array,
    state: FleetState,
    target_pos: Float[Array, "K 2"],
    target_exists: jax.Array,
    params: FleetParams,
    scenario: Scenario,
    *,
    time: Float[Array, ""] | None = None,
) -> FleetState:
    """Advance the fleet by one sensing step (move, measure, track, fuse).

    ``time`` (s) is the sensing instant, for the communication faults of the consensus
    (:func:`jaxmtt.fleet.observe_track_fuse`); ``None`` fuses over a fault-free network.
    """
    agents = jax.vmap(agent_step, in_axes=(0, 0, 0, None))(
        state.agents, state.control, params.v_max, scenario.sim.dt
    )
    visible = target_exists & ~occluded_batch(params.occ, target_pos)
    maps = state.search
    if maps is not None:
        maps = jax.vmap(predict_map, in_axes=(0, None, None))(maps, params.search, scenario.sim.dt)
    tables, next_label, maps = observe_track_fuse(
        key,
        state.tables,
        state.next_label,
        agents.pos,
        target_pos,
        visible,
        params,
        scenario,
        params.F,
        params.Q,
        time=time,
        maps=maps,
    )
    return state._replace(agents=agents, tables=tables, next_label=next_label, search=maps)


def fleet_ospa(
    tables: TrackTable,
    target_pos: Float[Array, "K 2"],
    target_exists: jax.Array,
    *,
    c: float,
    p: float,
) -> Float[Array, " n"]:
    """Per-agent OSPA of the confirmed track positions against the existing targets."""
    return jax.vmap(
        lambda t: ospa(t.mean[:, :2], t.status == CONFIRMED, target_pos, target_exists, c=c, p=p)
    )(tables)


def simulate(
    key: jax.Array,
    scenario: Scenario,
    policy: Policy,
    *,
    truth: Truth | None = None,
    ospa_c: float = 40.0,
    ospa_p: float = 2.0,
    dtype=jnp.float32,
) -> TrialResult:
    """Run one closed-loop trial (pure function of its key; jit it at the call site).

    Args:
        key: Trial key (noise of the sensors and the planner's samples; with a ``map.forest``
            also the trial's map, drawn from :func:`jaxmtt.world.forest.forest_key` of it).
        scenario: The scenario (static).
        policy: The decision function (static).
        truth: Ground truth to use; by default generated from the scenario's truth settings
            with the key :func:`jaxmtt.world.truth.truth_key` of ``key`` (shared across trials
            unless ``truth.per_trial``, then drawn from ``key``: the truth of ``trial_key(seed,
            trial)`` is the experiment's truth of that trial).
        ospa_c: OSPA cut-off.
        ospa_p: OSPA order.
        dtype: Floating dtype of the simulation.

    Returns:
        The trial's arrays (:class:`TrialResult`).
    """
    sim = scenario.sim
    n_steps = sim.epochs * sim.steps_per_epoch
    if truth is None:
        tcfg = scenario.truth
        tkey = truth_key(key, tcfg.truth_seed, tcfg.per_trial)
        truth = generate_truth(tkey, tcfg, scenario.map, n_steps, sim.dt)
    truth = Truth(truth.pos.astype(dtype), truth.vel.astype(dtype), truth.exists)
    circles = None
    if getattr(scenario.map, "forest", None) is not None:
        circles = forest_circles(forest_key(key), scenario.map, dtype)
    params = fleet_params(scenario, dtype, map_circles=circles)
    state0 = initial_state(scenario, dtype)
    steps = sim.steps_per_epoch

    def epoch(state: FleetState, inputs):
        e, k = inputs
        k_sense, k_policy = jax.random.split(k)

        def sense(st, xs):
            j, kk = xs
            s = e * steps + j + 1
            t = s.astype(dtype) * jnp.asarray(sim.dt, dtype)  # for the communication faults
            st = sensing_step(kk, st, truth.pos[s], truth.exists[s], params, scenario, time=t)
            return st, (st.agents.pos, st.agents.theta)

        state, (pos, theta) = jax.lax.scan(
            sense, state, (jnp.arange(steps), jax.random.split(k_sense, steps))
        )
        s_end = (e + 1) * steps
        score = fleet_ospa(state.tables, truth.pos[s_end], truth.exists[s_end], c=ospa_c, p=ospa_p)
        control_used = state.control
        state = state._replace(control=policy(k_policy, state, params).astype(dtype))
        n_conf = jnp.sum(state.tables.status == CONFIRMED, axis=-1)
        maps = state.search
        mass = None if maps is None else (jnp.sum(maps, axis=(1, 2)), jnp.min(maps, axis=0))
        return state, (pos, theta, control_used, state.tables, score, n_conf, mass)

    # Epoch 0 starts hovering: nothing is known yet, so the policy has no track to go to.
    _, (pos, theta, control, tables, score, n_conf, mass) = jax.lax.scan(
        epoch, state0, (jnp.arange(sim.epochs), jax.random.split(key, sim.epochs))
    )
    search_mass, search_map = (None, None) if mass is None else mass
    n = len(scenario.agents)
    agent_pos = jnp.concatenate([state0.agents.pos[None], pos.reshape(n_steps, n, 2)], axis=0)
    agent_theta = jnp.concatenate([state0.agents.theta[None], theta.reshape(n_steps, n)], axis=0)
    return TrialResult(
        truth=truth,
        agent_pos=agent_pos,
        agent_theta=agent_theta,
        control=control,
        tables=tables,
        ospa=score,
        ospa_fleet=jnp.mean(score, axis=-1),
        n_confirmed=n_conf,
        map_circles=circles,
        search_mass=search_mass,
        search_map=search_map,
    )


def trial_key(seed: int, trial: int | Int[Array, ""]) -> jax.Array:
    """The key of trial ``trial`` of an experiment with seed ``seed``."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), trial)


#: XLA options of the trial programs on a CPU: XLA CPU's elemental IR emitters instead of its
#: newer MLIR fusion emitters. Measured on the 2-core machine (``benchmarks/README.md``,
#: "Compile time"): the whole-trial compile takes 30-45 % less time (agent-by-agent 10.2 ->
#: 7.0 s, all-at-once 10.7 -> 6.3 s, greedy 8.7 -> 5.8 s), at a cost in the planners' trials
#: (agent-by-agent 1.39 -> 1.55 s, all-at-once 1.22 -> 1.43 s; greedy 0.38 -> 0.35 s, base
#: the same). ``JAXMTT_CPU_EMITTERS=fusion`` keeps XLA's defaults (for long batch runs).
CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}

#: Values of the ``JAXMTT_CPU_EMITTERS`` environment variable.
CPU_EMITTERS = ("elemental", "fusion")


def cpu_emitters() -> str:
    """The ``JAXMTT_CPU_EMITTERS`` choice (default ``elemental``); a bad value is an error."""
    value = os.environ.get("JAXMTT_CPU_EMITTERS", "elemental").strip().lower() or "elemental"
    if value not in CPU_EMITTERS:
        raise ValueError(
            f"JAXMTT_CPU_EMITTERS must be one of {', '.join(CPU_EMITTERS)}, got {value!r}"
        )
    return value


def trial_compiler_options(policy: str) -> dict | None:
    """XLA compiler options of the trial program of ``policy`` (None: XLA's defaults).

    :data:`CPU_COMPILER_OPTIONS` on a CPU backend whose XLA accepts them (checked once by
    compiling a trivial function), unless ``JAXMTT_CPU_EMITTERS=fusion``; else None. The same
    for every policy (``policy`` is kept for callers that key by it). Part of the compilation
    caches' keys, like any compile option.
    """
    del policy
    if cpu_emitters() == "fusion" or jax.default_backend() != "cpu":
        return None
    return dict(CPU_COMPILER_OPTIONS) if _cpu_options_supported() else None


def _cpu_options_supported() -> bool:
    if not hasattr(_cpu_options_supported, "ok"):
        try:
            jax.jit(lambda x: x + 1).lower(jnp.zeros(())).compile(dict(CPU_COMPILER_OPTIONS))
            ok = True
        except Exception:  # an XLA without the option: "No such compile option"
            ok = False
        _cpu_options_supported.ok = ok  # type: ignore[attr-defined]
    return _cpu_options_supported.ok  # type: ignore[attr-defined]


def result_arrays(res: TrialResult) -> dict[str, np.ndarray]:
    """Flatten a trial's arrays into named numpy arrays (the layout of a trial file)."""
    return {k: np.asarray(v) for k, v in named_arrays(res).items()}


def named_arrays(res: Any) -> dict[str, Any]:
    """The npz names of a trial's leaves (arrays, or shapes under ``jax.eval_shape``)."""
    out = {
        "truth_pos": res.truth.pos,
        "truth_vel": res.truth.vel,
        "truth_exists": res.truth.exists,
        "agent_pos": res.agent_pos,
        "agent_theta": res.agent_theta,
        "control": res.control,
        "ospa": res.ospa,
        "ospa_fleet": res.ospa_fleet,
        "n_confirmed": res.n_confirmed,
    }
    for name, arr in res.tables._asdict().items():
        out[f"tracks_{name}"] = arr
    if getattr(res, "map_circles", None) is not None:  # a forest scenario: the trial's map
        out["map_circles"] = res.map_circles
    for name in ("search_mass", "search_map"):  # an undetected-target map ([search])
        if getattr(res, name, None) is not None:
            out[name] = getattr(res, name)
    return out
