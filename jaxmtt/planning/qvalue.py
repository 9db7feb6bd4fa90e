"""Q-values of candidate joint first actions (see ``docs/planning.md`` for the formula).

Two implementations of the ``information`` fidelity compute the same numbers:

* :func:`rollout_reference` — one candidate, one sample, written with ordinary small-matrix
  algebra (``jnp.linalg``) and vmapped over samples and candidates: the readable reference;
* :mod:`jaxmtt.planning.fused` — the hot path: the same maths with every matrix entry a separate
  array whose trailing axis is the (candidate x sample) batch, so XLA compiles it to element-wise
  loops (no tiny batched matmuls or LAPACK calls).

The ``tracker`` fidelity runs the fused kernel's per-agent rollout with the imagined tracker
(:mod:`jaxmtt.planning.imagined`): imagined scans with misses, noise and false alarms,
associated by JPDA, fused by consensus by label.

:func:`q_values` is the public entry: one call evaluates a whole population of candidates over
all samples; jit it (or a function around it) at the call site.

Every fidelity imagines a fault-free network: the communication faults of the closed loop
(``consensus.p_loss``, ``dropout``, ``max_tracks_per_message``) are not modelled (why:
``docs/planning.md``, "Communication faults").
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxmtt.consensus import consensus_weights, proximity_graph
from jaxmtt.consensus.graph import consensus_power
from jaxmtt.filters.kalman import predict
from jaxmtt.fleet import FleetParams
from jaxmtt.models.motion import H_POS, clip_speed
from jaxmtt.planning.base_policy import (
    base_velocity,
    base_velocity_entries,
    map_target_offset,
)
from jaxmtt.planning.belief import (  # PlanInputs: re-exported, it lived here before
    Belief,
    PlanInputs,
    rollout_steps,
    sample_trajectories,
    step_model,
)
from jaxmtt.planning.rollout_model import (
    look_window,
    mwtp_penalty,
    rollout_params,
    search_reward,
    search_window,
)
from jaxmtt.sensors.camera import in_fov, noise_inv
from jaxmtt.utils.linalg import psd_inv, symmetrize
from jaxmtt.world.occlusion import occluded_batch

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

    from jaxmtt.config import Scenario
    from jaxmtt.planning.soft import Soft


def consensus_matrix(
    pos: Float[Array, "n 2"], comm_range: float, weights: str, iterations: int
) -> Float[Array, "n n"]:
    """``W^L`` for the proximity graph of ``pos`` (identity for ``L = 0``).

    :func:`jaxmtt.consensus.graph.consensus_power` of the graph's weights, as matrices (the
    fused kernel calls the same functions on its batched entries).
    """
    n = pos.shape[0]
    if iterations == 0:
        return jnp.eye(n, dtype=pos.dtype)
    W = consensus_weights(proximity_graph(pos, comm_range), weights).astype(pos.dtype)
    return consensus_power(W, iterations)


def _reward(
    omega: Float[Array, "n T 4 4"], counted, kind: str, cov: Float[Array, "n T 4 4"] | None = None
) -> Float[Array, ""]:
    """Reward of one step: mean over agents of the sum over the counted tracks (``[n, T]`` mask).

    ``info_trace``: ``tr(Omega)``; ``pos_cov_trace``: ``-tr(P_pos)``, with ``P`` given or
    ``Omega^-1``.
    """
    if kind == "info_trace":
        per = jnp.trace(omega, axis1=-2, axis2=-1)
    else:
        if cov is None:
            cov = jax.vmap(jax.vmap(psd_inv))(omega)
        per = -(cov[..., 0, 0] + cov[..., 1, 1])
    return jnp.mean(jnp.sum(jnp.where(counted, per, 0.0), axis=-1))


#: A custom planner reward: ``reward(omega, cov, counted) -> scalar`` for one imagined step, with
#: every agent's information matrices ``omega [n, T, 4, 4]`` and covariances ``cov [n, T, 4, 4]``
#: of the belief's tracks after the step's consensus, and ``counted [n, T]`` the tracks that count
#: (valid belief tracks; confirmed ones in the ``tracker`` fidelity). The built-in rewards are
#: ``mean over agents of sum over counted tracks`` of ``tr(omega)`` (``info_trace``) or
#: ``-tr(P_pos)`` (``pos_cov_trace``). See ``docs/extending.md``.
RewardFn = Callable[[jax.Array, jax.Array, jax.Array], jax.Array]


def _step_reward(omega, counted, kind: str, reward: RewardFn | None, cov=None):
    """The built-in reward ``kind``, or the custom ``reward`` when one is given."""
    if reward is None:
        return _reward(omega, counted, kind, cov=cov)
    if cov is None:
        cov = jax.vmap(jax.vmap(psd_inv))(omega)
    return jnp.asarray(reward(omega, cov, counted), omega.dtype).reshape(())


def terminal_cost(
    y: Float[Array, "T 2"],
    visible: Bool[Array, " T"],
    pos_trace: Float[Array, " T"],
    agent_pos: Float[Array, "n 2"],
    params: FleetParams,
    scenario: Scenario,
) -> Float[Array, ""]:
    """``planner.terminal`` of one rollout at the end of its horizon (0 for ``"none"``)."""
    pl = scenario.planner
    if pl.terminal == "none":
        return jnp.zeros((), y.dtype)
    return mwtp_penalty(
        y[:, 0],
        y[:, 1],
        visible,
        pos_trace,
        agent_pos[:, 0],
        agent_pos[:, 1],
        0.5 * params.cams.fov,
        pl.mwtp_gamma,
    )


def _period_action(plan, planned, k, m: int, base):
    """The action chosen at imagined step ``k``: the plan's where it is set, else ``base``.

    ``plan [Np, n, 2]``, ``planned [Np, n]``: in control period ``p = k // m < Np`` agent ``j``
    flies ``plan[p, j]`` when ``planned[p, j]``; every other agent-period flies the base policy.
    """
    n_plan = plan.shape[0]
    p = k // m
    pk = jnp.minimum(p, n_plan - 1)
    use = planned[pk] & (p < n_plan)
    return jnp.where(use[:, None], plan[pk], base)


def _map_base_velocity(pos, track_pos, info, valid, win, smass, v0, d0, *, v0_tau, sign):
    """``planner.search = "map"`` for one imagined agent on the window's current mass."""
    dx, dy, has = map_target_offset(
        pos, track_pos, info, valid, win.cx, win.cy, smass * win.open, v0=v0, d0=d0, period=v0_tau
    )
    dist = jnp.sqrt(dx * dx + dy * dy)
    return jnp.stack(base_velocity_entries(dx, dy, dist, has, v0, v0_tau, sign))


def rollout_reference(
    first_action: Float[Array, "n 2"],
    traj: Float[Array, "K1 T 4"],
    inputs: PlanInputs,
    scenario: Scenario,
    *,
    reward: RewardFn | None = None,
) -> Float[Array, ""]:
    """Sum of rewards of one imagined rollout, ``information`` fidelity (reference maths).

    ``traj`` holds the sampled targets at the ``K = N m`` imagined steps (:func:`rollout_steps`):
    every step moves, predicts, observes, fuses and collects a reward; the action changes at the
    start of every control period (the candidate in the first, the base policy after). The
    rollout of a one-period plan (:func:`rollout_plan_reference`).
    """
    n = first_action.shape[0]
    return rollout_plan_reference(
        first_action[None], jnp.ones((1, n), bool), traj, inputs, scenario, reward=reward
    )


def rollout_plan_reference(
    plan: Float[Array, "Np n 2"],
    planned: Bool[Array, "Np n"],
    traj: Float[Array, "K1 T 4"],
    inputs: PlanInputs,
    scenario: Scenario,
    *,
    reward: RewardFn | None = None,
    return_actions: bool = False,
) -> Float[Array, ""] | tuple[Float[Array, ""], Float[Array, "N n 2"]]:
    """Sum of rewards of one imagined rollout of a multi-period plan (reference maths).

    As :func:`rollout_reference`, with the actions of the first ``Np`` control periods given:
    agent ``j`` flies ``plan[p, j]`` in period ``p`` where ``planned[p, j]``, and the base policy
    wherever the plan is not set (``planned`` false, or ``p >= Np``). MCR plans one period (the
    candidate first action); NBO plans the whole horizon (``jaxmtt.planning.nbo``).

    ``return_actions``: also return the velocity every agent flew in each of the ``N`` control
    periods ``[N, n, 2]`` (after the speed clip): the base policy's plan where none was given.
    """
    belief = inputs.belief
    params = rollout_params(inputs.params, scenario)
    dtype = belief.mean.dtype
    pl, cs = scenario.planner, scenario.consensus
    tau = scenario.sim.period
    m, h = rollout_steps(scenario)
    Fn, Qn = step_model(scenario)
    F, Q = jnp.asarray(Fn, dtype), jnp.asarray(Qn, dtype)
    H = jnp.asarray(H_POS, dtype)
    n = inputs.agent_pos.shape[0]
    valid = belief.valid
    omega0 = jax.vmap(psd_inv)(belief.cov)
    q0 = jnp.einsum("tij,tj->ti", omega0, belief.mean)
    omega = jnp.broadcast_to(omega0, (n, *omega0.shape))
    q = jnp.broadcast_to(q0, (n, *q0.shape))
    win = search_window(inputs, scenario)
    smass0 = jnp.zeros((0,), dtype) if win is None else win.mass

    def step(carry, k):
        pos, omega, q, act, smass = carry
        cov = jax.vmap(jax.vmap(psd_inv))(omega)
        mean = jnp.einsum("ntij,ntj->nti", cov, q)
        info = jnp.trace(omega, axis1=-2, axis2=-1)
        if pl.search == "map":
            base = jax.vmap(
                partial(_map_base_velocity, v0_tau=tau, sign=pl.base_policy_sign),
                in_axes=(0, 0, 0, None, None, None, 0, 0),
            )(pos, mean[..., :2], info, valid, win, smass, params.v0, params.d0)
        else:
            base = jax.vmap(
                partial(base_velocity, period=tau, sign=pl.base_policy_sign, search=pl.search),
                in_axes=(0, 0, 0, None),
            )(pos, mean[..., :2], info, valid, v0=params.v0, d0=params.d0)
        new = _period_action(plan, planned, k, m, base)
        act = jnp.where(k % m == 0, jax.vmap(clip_speed)(new, params.v_max), act)
        pos = pos + h * act
        if win is not None:
            smass = look_window(smass, win, pos, params.cams.fov)
        mean, cov = jax.vmap(
            jax.vmap(predict, in_axes=(0, 0, None, None)), in_axes=(0, 0, None, None)
        )(mean, cov, F, Q)
        omega = jax.vmap(jax.vmap(psd_inv))(cov)
        q = jnp.einsum("ntij,ntj->nti", omega, mean)
        y = traj[k + 1, :, :2]
        vis = valid & ~occluded_batch(params.occ, y)

        def observe(p_i, fov, alpha, r0):
            seen = vis & in_fov(p_i, y, fov)
            Rinv = jax.vmap(noise_inv, in_axes=(None, 0, None, None))(p_i, y, alpha, r0)
            J = jnp.einsum("ki,tkl,lj->tij", H, Rinv, H)
            g = jnp.einsum("ki,tkl,tl->ti", H, Rinv, y)
            return jnp.where(seen[:, None, None], J, 0.0), jnp.where(seen[:, None], g, 0.0)

        J, g = jax.vmap(observe)(pos, params.cams.fov, params.cams.alpha, params.cams.r0)
        if pl.rollout_fusion == "central":
            # one shared belief: every sighting adds its full information to it
            omega, q = omega + jnp.sum(J, axis=0)[None], q + jnp.sum(g, axis=0)[None]
        else:
            omega, q = omega + J, q + g
            A = consensus_matrix(pos, cs.comm_range, cs.weights, cs.iterations)
            omega = symmetrize(jnp.einsum("ij,jtab->itab", A, omega))
            q = jnp.einsum("ij,jta->ita", A, q)
        counted = jnp.broadcast_to(valid[None, :], omega.shape[:2])
        r = _step_reward(omega, counted, pl.reward, reward)
        if pl.search_reward != "none":
            r = r + search_reward(smass0, smass, pl.search_cutoff)
        return (pos, omega, q, act, smass), (r, act)

    act0 = jnp.zeros_like(plan[0])
    (pos, omega, _, _, _), (rewards, acts) = jax.lax.scan(
        step, (inputs.agent_pos, omega, q, act0, smass0), jnp.arange(pl.horizon * m)
    )
    total = jnp.sum(rewards)
    if pl.terminal != "none":
        cov = jax.vmap(jax.vmap(psd_inv))(omega)
        pos_trace = jnp.mean(cov[..., 0, 0] + cov[..., 1, 1], axis=0)  # fleet mean [T]
        y = traj[-1, :, :2]
        vis = valid & ~occluded_batch(params.occ, y)
        total = total - terminal_cost(y, vis, pos_trace, pos, params, scenario)
    return (total, acts[::m]) if return_actions else total


def q_values_from_samples(
    trajs: Float[Array, "S N1 T 4"],
    scan_keys: Array | None,
    inputs: PlanInputs,
    first_actions: Float[Array, "P n 2"],
    scenario: Scenario,
    *,
    impl: str = "fused",
    reward: RewardFn | None = None,
    soft: Soft | None = None,
) -> Float[Array, " P"]:
    """Q-values of a population for given sampled trajectories (mean over samples).

    A custom ``reward`` (:data:`RewardFn`) runs on the reference path of the ``information``
    fidelity (the fused kernel computes only the built-in rewards, entry-wise) or in the
    ``tracker`` fidelity. The values of one-period plans (:func:`plan_values_from_samples`).
    """
    return plan_values_from_samples(
        trajs,
        scan_keys,
        inputs,
        first_actions[:, None],
        None,
        scenario,
        impl=impl,
        reward=reward,
        soft=soft,
    )


def plan_values_from_samples(
    trajs: Float[Array, "S N1 T 4"],
    scan_keys: Array | None,
    inputs: PlanInputs,
    plans: Float[Array, "P Np n 2"],
    planned: Bool[Array, "Np n"] | None,
    scenario: Scenario,
    *,
    impl: str = "fused",
    reward: RewardFn | None = None,
    soft: Soft | None = None,
) -> Float[Array, " P"]:
    """Values of a population of plans for given trajectories (mean over the trajectories).

    Args:
        trajs: Target trajectories ``[S, K + 1, T, 4]`` (sampled for MCR; the one nominal
            trajectory for NBO).
        scan_keys: One key per trajectory (the ``tracker`` fidelity: they draw the imagined
            scans, shared by every plan), else None.
        inputs: Belief, agent positions and fleet parameters.
        plans: Candidate joint plans ``[P, Np, n, 2]``: the velocity of every agent in each of
            the first ``Np`` control periods (``Np <= planner.horizon``).
        planned: Which agent-periods follow the plan ``[Np, n]`` (the others fly the base
            policy, see :func:`rollout_plan_reference`); None: all of them.
        scenario: Static configuration.
        impl: ``"fused"`` or ``"reference"`` for the ``information`` fidelity (the tracker
            fidelity has the fused implementation only).
        reward: A custom reward (:data:`RewardFn`; information fidelity only).
        soft: The edges of the smooth Q-value (:class:`jaxmtt.planning.soft.Soft`, the
            gradient optimiser's; the fused kernel's ``information`` fidelity, built-in
            rewards only); None: the hard Q-value.

    Returns:
        ``[P]``: the sum of the horizon's rewards (minus the terminal cost) averaged over the
        trajectories.
    """
    n_plan, n = plans.shape[1], plans.shape[2]
    if n_plan > scenario.planner.horizon:
        raise ValueError(
            f"plans have {n_plan} periods: allowed at most planner.horizon = "
            f"{scenario.planner.horizon}"
        )
    fid = scenario.planner.fidelity
    if soft is not None:
        if reward is not None or impl != "fused":
            raise ValueError(
                "planner.optimizer = 'gradient' or 'de+gradient' climbs the soft Q-value, which "
                "only the fused kernel with the built-in rewards (planner.reward) has: the soft "
                "Q-value needs impl = 'fused' and reward = None; a custom reward needs "
                "planner.optimizer = 'de'"
            )
        from jaxmtt.planning.fused import plan_values_fused

        return plan_values_fused(trajs, inputs, plans, planned, scenario, None, soft=soft)
    if fid == "tracker":
        if reward is not None:
            raise ValueError(
                "a custom reward runs on the information fidelity's reference rollout; the "
                "tracker fidelity computes the built-in rewards only (planner.reward)"
            )
        if scan_keys is None:
            raise ValueError("the tracker fidelity needs scan_keys (one key per trajectory)")
    if (impl == "fused" and reward is None) or fid == "tracker":
        from jaxmtt.planning.fused import plan_values_fused

        return plan_values_fused(trajs, inputs, plans, planned, scenario, scan_keys)
    if planned is None:
        planned = jnp.ones((n_plan, n), bool)
    if impl == "reference" or reward is not None:
        one = jax.vmap(
            lambda u, tr: rollout_plan_reference(u, planned, tr, inputs, scenario, reward=reward),
            in_axes=(None, 0),
        )
        return jax.vmap(lambda u: jnp.mean(one(u, trajs)))(plans)
    raise ValueError(f"impl = {impl!r} is not known: choose 'fused' or 'reference'")


def draw_samples(key: Array, belief: Belief, scenario: Scenario) -> tuple[Array, Array]:
    """The trajectories and scan keys of one decision (shared by all its candidates)."""
    pl = scenario.planner
    k_traj, k_scan = jax.random.split(key)
    F, Q = step_model(scenario)
    n_steps = pl.horizon * rollout_steps(scenario)[0]
    trajs = sample_trajectories(k_traj, belief, pl.samples, n_steps, F, Q)
    return trajs, jax.random.split(k_scan, pl.samples)


def q_values(
    key: Array,
    inputs: PlanInputs,
    first_actions: Float[Array, "P n 2"],
    scenario: Scenario,
    *,
    impl: str = "fused",
    reward: RewardFn | None = None,
) -> Float[Array, " P"]:
    """Q-values of a population of joint first actions: one call for all candidates and samples.

    Args:
        key: Key of the decision's samples (the same key gives the same samples for any
            population: common random numbers).
        inputs: Belief, agent positions and fleet parameters.
        first_actions: Candidate joint first actions (velocities) ``[P, n, 2]``.
        scenario: Static configuration (planner horizon, samples, reward, fidelity, consensus).
        impl: ``"fused"`` (fast) or ``"reference"`` for the ``information`` fidelity.
        reward: A custom reward (:data:`RewardFn`) instead of ``planner.reward`` (then the
            ``information`` fidelity uses the reference implementation).

    Returns:
        ``Q[P]``: the sum of the horizon's rewards averaged over the samples.
    """
    trajs, scan_keys = draw_samples(key, inputs.belief, scenario)
    return q_values_from_samples(
        trajs, scan_keys, inputs, first_actions, scenario, impl=impl, reward=reward
    )
