"""Rollout policies: improvement over the base policy, jit equality, one compile per trial."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.fleet import FleetState, fleet_params
from jaxmtt.planning.policies import (
    POLICY_NAMES,
    all_at_once_decide,
    base_policy_decide,
    make_policy,
    optimise_agents,
)
from jaxmtt.sim.closed_loop import simulate, trial_key
from jaxmtt.types import CONFIRMED, AgentState
from jaxmtt.world.scenario_io import load_scenario


def _small(sc, **planner):
    kw = dict(samples=8, horizon=2, population=8, generations=3, all_at_once_population_per_dim=4)
    kw.update(planner)
    return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **kw))


@pytest.fixture(scope="module")
def decision_state():
    """The fleet after 4 base-policy epochs of a parking trial (tracks confirmed)."""
    sc = load_scenario("parking")
    sc4 = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, epochs=4))
    with jax.disable_jit(False):
        res = jax.jit(lambda k: simulate(k, sc4, make_policy("base", sc4)))(trial_key(0, 0))
    tables = jax.tree.map(lambda a: a[-1], res.tables)
    agents = AgentState(res.agent_pos[-1], res.agent_theta[-1], jnp.asarray(res.control[-1]))
    state = FleetState(agents, tables, jnp.zeros(3, jnp.int32), jnp.asarray(res.control[-1]))
    assert int(jnp.min(jnp.sum(tables.status == CONFIRMED, axis=-1))) >= 2
    return sc, state, fleet_params(sc)


def test_policy_names():
    assert set(POLICY_NAMES) == {"base", "greedy", "agent-by-agent", "all-at-once"}
    with pytest.raises(ValueError, match="policy"):
        make_policy("nope", load_scenario("parking"))


@pytest.mark.jitted
def test_agent_by_agent_steps_never_lower_q(decision_state):
    sc, state, params = decision_state
    sc = _small(sc, population=8, generations=4)

    @jax.jit
    def run(key):
        base_u = base_policy_decide(sc)(None, state, params)
        return (base_u, *optimise_agents(key, state, params, sc, base_u))

    for k in range(2):
        base_u, u, q_before, q_after = run(jax.random.PRNGKey(k))
        assert np.all(np.asarray(q_after) >= np.asarray(q_before) - 1e-4 * np.abs(q_before))
        assert np.all(np.linalg.norm(np.asarray(u), axis=-1) <= np.asarray(params.v_max) + 1e-4)
    # DE does find something better than the base policy in at least one agent's turn
    assert np.any(np.asarray(q_after) > np.asarray(q_before) * (1 + 1e-3))


@pytest.mark.jitted
def test_all_at_once_not_below_base(decision_state):
    sc, state, params = decision_state
    sc = _small(sc)
    decide = all_at_once_decide(sc)
    opt = jax.jit(decide.optimise)
    for k in range(2):
        u, q_base, q_best = opt(jax.random.PRNGKey(k), state, params)
        assert float(q_best) >= float(q_base) - 1e-4 * abs(float(q_base))


@pytest.mark.jitted
def test_jitted_decision_equals_unjitted(decision_state):
    """The planner entry point (Algorithm 1: DE + Q-value + base policy) jitted vs eager.

    Greedy is agent-by-agent with horizon 1; the short horizon keeps the eager run cheap.
    """
    sc, state, params = decision_state
    sc = _small(sc, samples=2, population=4, generations=1)
    decide = make_policy("greedy", sc)
    key = jax.random.PRNGKey(3)
    u_jit = jax.jit(decide)(key, state, params)
    with jax.disable_jit():
        u_eager = decide(key, state, params)
    np.testing.assert_allclose(np.asarray(u_jit), np.asarray(u_eager), rtol=1e-4, atol=1e-4)


@pytest.mark.jitted
def test_forty_epoch_trial_compiles_once():
    sc = _small(load_scenario("parking"), samples=2, population=4, generations=1)
    decide = make_policy("agent-by-agent", sc)
    fn = jax.jit(lambda k, t: simulate(k, sc, decide, trial=t))
    outs = [fn(trial_key(1, t), jnp.int32(t)) for t in range(2)]
    assert fn._cache_size() == 1
    assert outs[0].ospa_fleet.shape == (sc.sim.epochs,) == (40,)
    assert np.all(np.isfinite(np.asarray(outs[1].ospa_fleet)))
