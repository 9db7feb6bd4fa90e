"""Nominal belief-state optimisation (NBO): plan every control period of the horizon.

The authors' follow-up (SMA-NBO, Li, Krakow, Gopalswamy, IROS 2022, after Miller, Harris and
Chong 2009) replaces the Monte Carlo rollout (MCR) of :mod:`jaxmtt.planning.qvalue` in two ways:

* one **nominal** target trajectory per track instead of ``planner.samples`` sampled ones: the
  track mean propagated by the motion model without noise (:func:`nominal_trajectory`), with the
  covariance propagated by the information filter along it (the same rollout maths as MCR);
* the decision variable is an agent's whole **plan** (a velocity for each of the ``N`` control
  periods of the horizon: ``2 N`` numbers), not only its first action; the base policy flies only
  where no plan is set.

The objective of a plan is the MCR rollout's (the sum of the horizon's rewards minus the terminal
cost) on the nominal trajectory: :func:`plan_values`, one compiled call per DE population, the
same kernels as the MCR Q-value (:func:`jaxmtt.planning.qvalue.plan_values_from_samples`).

Three decision schemes (the policies are in :mod:`jaxmtt.planning.policies`):

* **sequential** (:func:`optimise_sequential`, ``nbo-agent-by-agent``): each agent in index
  order optimises its own plan on its own belief; the agents before it fly the plans they chose
  (their *intents*, whole horizons), the agents after it their base action now and the base
  policy after;
* **centralised** (:func:`optimise_joint`, ``nbo-all-at-once``): one optimisation of the whole
  team's plan (``2 n N`` numbers) on agent 0's belief;
* **dec-POMDP** (``nbo-independent``): every agent runs the centralised optimisation on its own
  belief and flies its own part of the result.

Every DE is seeded with the base policy's plan along the nominal trajectory (and the constant
base action), and keeps its best member: the chosen plan's objective is never below the base
policy's on the same nominal trajectory. See ``docs/planning.md``, "NBO".
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.planning import de, optimize
from jaxmtt.planning.belief import Belief, PlanInputs, rollout_steps, step_model
from jaxmtt.planning.qvalue import RewardFn, plan_values_from_samples, rollout_plan_reference

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

    from jaxmtt.config import Scenario
    from jaxmtt.planning.soft import Soft
    from jaxmtt.search.map import PlanWindow


def nominal_trajectory(belief: Belief, scenario: Scenario) -> Float[Array, "1 K1 T 4"]:
    """The nominal (noise-free) trajectory of every track over the rollout's ``K`` steps.

    ``x(0) = mean``, ``x(k + 1) = F x(k)`` with the imagined step's ``F``
    (:func:`jaxmtt.planning.belief.step_model`): the maximum a posteriori prediction of the
    tracks under the constant-velocity model. Returned with a leading sample axis of 1, the
    layout of the MCR samples.
    """
    F, _ = step_model(scenario)
    F = jnp.asarray(F, belief.mean.dtype)
    K = scenario.planner.horizon * rollout_steps(scenario)[0]

    def step(x, _):
        x = x @ F.T
        return x, x

    _, xs = jax.lax.scan(step, belief.mean, None, length=K)
    return jnp.concatenate([belief.mean[None], xs], axis=0)[None]


#: Folded into a DE key for the key of the ``tracker`` fidelity's imagined scans.
SCAN_TAG = 0x5CA4


def plan_values(
    inputs: PlanInputs,
    plans: Float[Array, "P N n 2"],
    planned: Bool[Array, "N n"] | None,
    scenario: Scenario,
    *,
    impl: str = "fused",
    reward: RewardFn | None = None,
    scan_key: jax.Array | None = None,
    soft: Soft | None = None,
) -> Float[Array, " P"]:
    """The NBO objective of a population of joint plans: one call for the whole population.

    Args:
        inputs: The planning belief, the agents' positions and the fleet parameters.
        plans: Candidate joint plans ``[P, N, n, 2]`` (a velocity per period and agent).
        planned: Which agent-periods follow the plans ``[N, n]`` (the others fly the base
            policy); None: all.
        scenario: Static configuration (horizon, reward, terminal, consensus).
        impl: ``"fused"`` or ``"reference"`` (as the MCR Q-value).
        reward: A custom reward of one imagined step (:data:`jaxmtt.planning.qvalue.RewardFn`).
        scan_key: The ``tracker`` fidelity's key of the imagined scans along the nominal
            trajectory (shared by every plan); None: a fixed key.
        soft: The smooth objective's edges (the gradient optimiser's,
            :class:`jaxmtt.planning.soft.Soft`); None: the hard objective.

    Returns:
        ``[P]``: the rollout's sum of rewards minus its terminal cost on the nominal trajectory
        (maximised).
    """
    traj = nominal_trajectory(inputs.belief, scenario)
    keys = None
    if scenario.planner.fidelity == "tracker":
        keys = (jax.random.PRNGKey(0) if scan_key is None else scan_key)[None]
    return plan_values_from_samples(
        traj, keys, inputs, plans, planned, scenario, impl=impl, reward=reward, soft=soft
    )


def base_plan(
    inputs: PlanInputs,
    plan: Float[Array, "N n 2"],
    planned: Bool[Array, "N n"],
    scenario: Scenario,
) -> Float[Array, "N n 2"]:
    """The velocities flown in the nominal rollout of ``plan``: the base policy where unplanned."""
    traj = nominal_trajectory(inputs.belief, scenario)[0]
    return rollout_plan_reference(plan, planned, traj, inputs, scenario, return_actions=True)[1]


class PlanDecision(NamedTuple):
    """What an NBO optimisation chose.

    Attributes:
        plan: The joint plan ``[N, n, 2]`` (the team flies ``plan[0]`` now).
        value_base: Objective of the base policy's plan (the DE's first seed), per optimisation.
        value_best: Objective of the chosen plan, per optimisation (``>= value_base``).
    """

    plan: Float[Array, "N n 2"]
    value_base: Float[Array, " k"]
    value_best: Float[Array, " k"]


def _heading(v):
    return jnp.arctan2(v[..., 1], v[..., 0])


def _polar_box(v_max: Float[Array, " k"], center: Float[Array, " k"], N: int):
    """DE box of ``k`` agents' plans, agent-major: ``x[2 (a N + p) : ...] = (speed, heading)``."""
    k = v_max.shape[0]
    return de.polar_bounds(jnp.repeat(v_max, N), k * N, heading_center=jnp.repeat(center, N))


def _plans_of(x: Float[Array, "... D"], k: int, N: int) -> Float[Array, "... N k 2"]:
    """Velocities ``[..., N, k, 2]`` of agent-major polar plans ``[..., 2 k N]``."""
    return _plans_of_velocities(de.polar_to_velocity(x), k, N)


def _plans_of_velocities(v: Float[Array, "... kN 2"], k: int, N: int) -> Float[Array, "... N k 2"]:
    """Plans ``[..., N, k, 2]`` of agent-major velocity pairs ``[..., k N, 2]``."""
    v = v.reshape(*v.shape[:-2], k, N, 2)
    return jnp.swapaxes(v, -3, -2)


def _polar_of(plan: Float[Array, "N k 2"], center: Float[Array, " k"]) -> Float[Array, " D"]:
    """Agent-major polar coordinates of a plan ``[N, k, 2]`` (inverse of :func:`_plans_of`)."""
    N = plan.shape[0]
    v = jnp.swapaxes(plan, 0, 1).reshape(-1, 2)  # [k N, 2]
    return de.velocity_to_polar(v, heading_center=jnp.repeat(center, N))


def _base_start(base_u: Float[Array, "n 2"], N: int) -> tuple[Array, Array]:
    """The team's plan before anyone decides: ``(plan, planned)``.

    Every agent flies its base action now (period 0 fixed), the base policy after.
    """
    n = base_u.shape[0]
    return jnp.broadcast_to(base_u, (N, n, 2)), jnp.zeros((N, n), bool).at[0].set(True)


def _settings(scenario: Scenario, dims: int) -> de.DESettings:
    pl = scenario.planner
    population = max(4, pl.nbo_population_per_dim * dims)
    return de.planner_settings(pl, population, generations=pl.nbo_generations)


def optimise_agent(
    key: jax.Array,
    i: int | jax.Array,
    plan: Float[Array, "N n 2"],
    planned: Bool[Array, "N n"],
    inputs: PlanInputs,
    base_u: Float[Array, "n 2"],
    scenario: Scenario,
    *,
    reward: RewardFn | None = None,
) -> tuple[Float[Array, "N n 2"], Bool[Array, "N n"], Float[Array, ""], Float[Array, ""]]:
    """Agent ``i``'s turn of sequential NBO: the best plan of its own, the others' fixed.

    Args:
        key: DE key of the turn.
        i: The agent (may be traced).
        plan: The team's current plan ``[N, n, 2]``: the intents of the agents that decided,
            the base action now of those that did not.
        planned: Which agent-periods of ``plan`` are fixed ``[N, n]`` (the others fly the base
            policy in the rollout).
        inputs: Agent ``i``'s planning belief, the agents' positions, the fleet parameters.
        base_u: The base policy's action of every agent now ``[n, 2]`` (centres the heading
            box; its constant repetition is the DE's second seed).
        scenario: Static configuration.
        reward: A custom reward.

    Returns:
        ``(plan, planned, value_base, value_best)``: the plan with agent ``i``'s row set to its
        choice, ``planned`` with agent ``i``'s column set, and the objective of the base
        policy's plan for agent ``i`` (the first seed) and of the chosen plan.
    """
    N = scenario.planner.horizon
    n = plan.shape[1]
    settings = _settings(scenario, 2 * N)
    mine = planned.at[:, i].set(True)
    center = _heading(base_u[i])[None]
    lower, upper = _polar_box(inputs.params.v_max[i][None], center, N)
    scan_key = jax.random.fold_in(key, SCAN_TAG)

    def values(v, soft=None):  # v [P, N, 2]: agent i's plans
        own = _plans_of_velocities(v, 1, N)[..., 0, :]  # [P, N, 2]
        plans = jnp.broadcast_to(plan, (v.shape[0], N, n, 2)).at[:, :, i].set(own)
        return plan_values(
            inputs, plans, mine, scenario, reward=reward, scan_key=scan_key, soft=soft
        )

    flown = base_plan(inputs, plan, planned, scenario)[:, i][:, None]  # [N, 1, 2]
    const = jnp.broadcast_to(base_u[i], (N, 1, 2))
    seeds = jnp.stack([_polar_of(flown, center), _polar_of(const, center)])
    r = optimize.maximize(key, values, lower, upper, settings, scenario, seeds=seeds)
    plan = plan.at[:, i].set(_plans_of_velocities(r.best_v, 1, N)[:, 0])
    return plan, mine, r.seed_f[0], r.best_f


def optimise_sequential(
    key: jax.Array,
    beliefs: Belief,
    inputs: PlanInputs,
    base_u: Float[Array, "n 2"],
    scenario: Scenario,
    *,
    reward: RewardFn | None = None,
    windows: PlanWindow | None = None,
) -> PlanDecision:
    """Sequential NBO (SMA-NBO): each agent in turn optimises its plan, given the intents.

    Agent ``i``'s turn is :func:`optimise_agent` on its own belief; the agents before it fly the
    plans they chose, those after it their base action now and the base policy after.

    Args:
        key: Key of the decision (one DE key per agent is folded from it).
        beliefs: Every agent's planning belief, stacked ``[n, T, ...]``.
        inputs: Agent positions and fleet parameters (``inputs.belief`` is ignored).
        base_u: The base policy's action of every agent now ``[n, 2]``.
        scenario: Static configuration.
        reward: A custom reward (runs on the reference rollout).
        windows: Every agent's window of its undetected-target map, stacked ``[n, C]``
            (agent ``i`` plans on its own), or None (no map).

    Returns:
        The joint plan (row ``p``: every agent's velocity in period ``p``) and, per agent, the
        objective of the base policy's plan and of the chosen one, on that agent's belief.
    """
    N = scenario.planner.horizon
    n = base_u.shape[0]
    plan0, planned0 = _base_start(base_u, N)

    def turn(carry, i):
        plan, planned = carry
        inp = inputs._replace(belief=jax.tree.map(lambda a: a[i], beliefs))
        if windows is not None:
            inp = inp._replace(window=jax.tree.map(lambda a: a[i], windows))
        k = jax.random.fold_in(key, i)
        plan, planned, v0, v1 = optimise_agent(
            k, i, plan, planned, inp, base_u, scenario, reward=reward
        )
        return (plan, planned), (v0, v1)

    (plan, _), (v0, v1) = jax.lax.scan(turn, (plan0, planned0), jnp.arange(n))
    return PlanDecision(plan, v0, v1)


def optimise_joint(
    key: jax.Array,
    inputs: PlanInputs,
    base_u: Float[Array, "n 2"],
    scenario: Scenario,
    *,
    reward: RewardFn | None = None,
) -> PlanDecision:
    """Centralised NBO: one DE over the whole team's plan (``2 n N`` numbers) on one belief.

    Args:
        key: DE key.
        inputs: The planning belief, the agents' positions and the fleet parameters.
        base_u: The base policy's action of every agent now ``[n, 2]``.
        scenario: Static configuration.
        reward: A custom reward.

    Returns:
        The joint plan and the objectives ``[1]`` of the base policy's plan and the chosen one.
    """
    N = scenario.planner.horizon
    n = base_u.shape[0]
    settings = _settings(scenario, 2 * n * N)
    center = _heading(base_u)
    lower, upper = _polar_box(inputs.params.v_max, center, N)

    scan_key = jax.random.fold_in(key, SCAN_TAG)

    def values(v, soft=None):
        plans = _plans_of_velocities(v, n, N)
        return plan_values(
            inputs, plans, None, scenario, reward=reward, scan_key=scan_key, soft=soft
        )

    plan0, planned0 = _base_start(base_u, N)
    flown = base_plan(inputs, plan0, planned0, scenario)
    seeds = jnp.stack([_polar_of(flown, center), _polar_of(plan0, center)])
    r = optimize.maximize(key, values, lower, upper, settings, scenario, seeds=seeds)
    return PlanDecision(_plans_of_velocities(r.best_v, n, N), r.seed_f[:1], r.best_f[None])
