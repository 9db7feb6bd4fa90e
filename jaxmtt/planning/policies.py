"""Decision functions of the fleet: ``decide(key, state, params) -> velocities[n, 2]``.

Each policy is built from a scenario by :func:`make_policy` and is a pure function, jitted by the
caller (the closed loop jits a whole trial around it; ``jax.jit(make_policy(name, scenario))``
jits one decision).

* ``base`` — the paper's base policy for every agent.
* ``agent-by-agent`` — the paper's Algorithm 1: start from the base policy, then for each agent in
  turn (index order) maximise the Q-value over its own 2-D action by Differential Evolution, the
  others fixed (those already decided at their new values). Each agent plans on its own
  post-consensus tracks with its own samples. The agent's base action is a member of the initial
  population and the best member is kept, so on the same samples the decision's Q is never below
  that of the actions it started from.
* ``greedy`` — agent-by-agent with horizon 1 (the paper's greedy baseline).
* ``all-at-once`` — one DE over the 2n-dimensional joint action on one belief (centralised:
  agent 0's post-consensus tracks), seeded with the joint base action; the population is
  ``planner.all_at_once_population_per_dim * 2n`` (scaled with the dimension).

Actions are optimised in polar form (speed in ``[0, v_max]``, heading in a ``2 pi`` box centred on
the base-policy heading, see ``docs/de.md``).
"""

from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxmtt.fleet import FleetParams, FleetState, Policy
from jaxmtt.numbers import replace
from jaxmtt.planning import de
from jaxmtt.planning.base_policy import base_policy, coverage_velocity, info_traces
from jaxmtt.planning.belief import Belief, belief_from_table
from jaxmtt.planning.qvalue import PlanInputs, draw_samples, q_values_from_samples
from jaxmtt.types import CONFIRMED

if TYPE_CHECKING:
    from jaxmtt.config import Scenario


def base_policy_decide(scenario: Scenario) -> Policy:
    """The paper's base policy for every agent, on its own post-consensus tracks.

    With ``planner.search = "uncertain"`` an agent with no track within ``d0`` flies toward the
    most uncertain track of its picture; with ``planner.coverage = "bounce"`` an agent with no
    track at all flies the coverage pattern (``jaxmtt.planning.base_policy``).
    """
    pl = scenario.planner
    period = scenario.sim.period
    n = len(scenario.agents)

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        del key
        u = jax.vmap(
            partial(base_policy, period=period, sign=pl.base_policy_sign, search=pl.search)
        )(state.agents.pos, state.tables, v0=params.v0, d0=params.d0)
        if pl.coverage == "hover":
            return u
        heading0 = jnp.pi / 4 + 2 * jnp.pi * jnp.arange(n, dtype=u.dtype) / n
        sweep = jax.vmap(
            partial(coverage_velocity, bounds=params.bounds, period=period), in_axes=(0, 0, 0, 0)
        )(state.agents.pos, state.agents.vel, heading0, params.cams.fov, v0=params.v0)
        none = ~jnp.any(state.tables.status == CONFIRMED, axis=-1)
        return jnp.where(none[:, None], sweep, u)

    return decide


def _de_settings(scenario: Scenario, population: int) -> de.DESettings:
    pl = scenario.planner
    return de.DESettings(
        population=population,
        generations=pl.generations,
        F=pl.de_f,
        CR=pl.de_cr,
        strategy=pl.strategy,
    )


def planning_belief(table, max_tracks: int) -> Belief:
    """The CONFIRMED tracks of a table, compacted into ``max_tracks`` slots.

    Confirmed tracks come first (stable order); if there are more than ``max_tracks`` the ones
    with the largest information (most certain, least worth planning for) are dropped.
    """
    b = belief_from_table(table)
    key = jnp.where(b.valid, info_traces(table), jnp.inf)
    order = jnp.argsort(key, stable=True)[:max_tracks]
    return Belief(b.mean[order], b.cov[order], b.valid[order])


def _heading_of(v):
    return jnp.arctan2(v[..., 1], v[..., 0])


def optimise_agents(key, state, params, scenario, base_u):
    """Algorithm 1: optimise each agent's action in turn, the others fixed.

    Returns:
        ``(u, q_before, q_after)``: the joint action, and for each agent ``i`` the Q-value (on
        agent ``i``'s belief and samples) of the joint action before and after its turn.
        ``q_after >= q_before`` because the action before the turn seeds the population and
        the best member is kept.
    """
    pl = scenario.planner
    n = base_u.shape[0]
    settings = _de_settings(scenario, pl.population)

    # A lax.scan over the agents (not a Python loop): the Q-value and the DE are traced and
    # compiled once, whatever the number of agents.
    def turn(u, i):
        k_samples, k_de = jax.random.split(jax.random.fold_in(key, i))
        table_i = jax.tree.map(lambda a: a[i], state.tables)
        belief = planning_belief(table_i, pl.belief_tracks)
        inputs = PlanInputs(belief, state.agents.pos, params)
        trajs, scan_keys = draw_samples(k_samples, belief, scenario)
        center = _heading_of(u[i])
        lower, upper = de.polar_bounds(params.v_max[i], 1, heading_center=center)

        def fitness(pop):
            v = de.polar_to_velocity(pop)[:, 0, :]  # [P, 2]
            U = jnp.broadcast_to(u, (pop.shape[0], n, 2)).at[:, i, :].set(v)
            return q_values_from_samples(trajs, scan_keys, inputs, U, scenario)

        seed = de.velocity_to_polar(u[i][None], heading_center=center)[None, :]
        res = de.maximize(k_de, fitness, lower, upper, settings, seeds=seed)
        u_new = u.at[i].set(de.polar_to_velocity(res.best_x)[0])
        return u_new, (fitness(seed)[0], res.best_f)

    u, (q_before, q_after) = jax.lax.scan(turn, base_u, jnp.arange(n))
    return u, q_before, q_after


def _base_actions(scenario, state, params):
    return base_policy_decide(scenario)(None, state, params)


def agent_by_agent_decide(scenario: Scenario, *, horizon: int | None = None) -> Policy:
    """The paper's agent-by-agent rollout (Algorithm 1), horizon ``planner.horizon``."""
    sc = scenario
    if horizon is not None:
        # Unvalidated replace: the scenario's numbers may be arrays (jaxmtt.numbers).
        sc = replace(scenario, planner=replace(scenario.planner, horizon=horizon))

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        base_u = _base_actions(sc, state, params)
        return optimise_agents(key, state, params, sc, base_u)[0]

    return decide


def greedy_decide(scenario: Scenario) -> Policy:
    """The paper's greedy baseline: agent-by-agent with horizon 1."""
    return agent_by_agent_decide(scenario, horizon=1)


def all_at_once_decide(scenario: Scenario) -> Policy:
    """Centralised rollout: one DE over the joint action of all agents, on agent 0's belief."""
    pl = scenario.planner
    n = len(scenario.agents)
    population = pl.all_at_once_population_per_dim * 2 * n
    settings = _de_settings(scenario, population)

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        return optimise_joint(key, state, params)[0]

    def optimise_joint(key: jax.Array, state: FleetState, params: FleetParams):
        base_u = _base_actions(scenario, state, params)
        k_samples, k_de = jax.random.split(key)
        belief = planning_belief(jax.tree.map(lambda a: a[0], state.tables), pl.belief_tracks)
        inputs = PlanInputs(belief, state.agents.pos, params)
        trajs, scan_keys = draw_samples(k_samples, belief, scenario)
        center = _heading_of(base_u)
        lower, upper = de.polar_bounds(params.v_max, n, heading_center=center)

        def fitness(pop):
            return q_values_from_samples(
                trajs, scan_keys, inputs, de.polar_to_velocity(pop), scenario
            )

        seed = de.velocity_to_polar(base_u, heading_center=center)[None, :]
        res = de.maximize(k_de, fitness, lower, upper, settings, seeds=seed)
        return de.polar_to_velocity(res.best_x), fitness(seed)[0], res.best_f

    decide.optimise = optimise_joint  # (u, q_base, q_best) for tests and diagnostics
    return decide


_POLICIES = {
    "base": base_policy_decide,
    "greedy": greedy_decide,
    "agent-by-agent": agent_by_agent_decide,
    "all-at-once": all_at_once_decide,
}

#: Names accepted by :func:`make_policy`.
POLICY_NAMES = tuple(_POLICIES)


def make_policy(name: str, scenario: Scenario) -> Policy:
    """The decision function called ``name`` for ``scenario``.

    Raises:
        ValueError: For an unknown name (the message lists the known ones), or a planner
            setting that cannot be used yet (:func:`jaxmtt.config.check_fidelity_usable`).
    """
    from jaxmtt.config import check_fidelity_usable

    if name not in _POLICIES:
        raise ValueError(f"policy = {name!r} is not known: choose from {list(POLICY_NAMES)}")
    if name != "base":
        check_fidelity_usable(scenario.planner)
    return _POLICIES[name](scenario)
