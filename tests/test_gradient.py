"""The gradient optimiser: the soft Q-value, its gradient, its hard limit, and the optimiser.

The soft Q-value (``jaxmtt/planning/soft.py``) is the fused kernel with logistic FoV edges and
a softmax base-policy choice. Its gradient with respect to the candidates' velocities is
checked against central finite differences (float64, eager) on the world of
``tests/test_qvalue.py`` (an occluded track, an invalid filler slot, a non-complete graph),
at random velocities; with the edge width and the choice temperature -> 0 it equals the hard
Q-value. The optimiser (``jaxmtt/planning/optimize.py``) is checked on a concave toy objective
whose maximiser is known (the projection onto the speed disc) and, on a parking decision, never
to return less than its seeds' hard Q-value.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_qvalue import TRAJS, make_scenario, plan_inputs

from jaxmtt.config import ConfigError, PlannerConfig
from jaxmtt.planning import de, optimize
from jaxmtt.planning.fused import plan_values_fused
from jaxmtt.planning.qvalue import plan_values_from_samples
from jaxmtt.planning.soft import Soft, choice_weights, log_within

#: (comm_range, terminal, periods): the shared path (complete graph), the per-agent path with
#: the MWTP terminal, and NBO-style plans over 2 periods with the mwtp terminal.
GRAD_CASES = [(200.0, "none", 1), (22.0, "mwtp", 1), (200.0, "mwtp", 2)]


def _values(sc, soft):
    inputs = plan_inputs(sc)
    trajs = jnp.asarray(TRAJS)

    def f(v):  # v [P, Np, n, 2]
        return plan_values_fused(trajs, inputs, v, None, sc, soft=soft)

    return f


def _velocities(rng, P, periods, n=3, v_max=5.0):
    speed = rng.uniform(0.5, 0.9 * v_max, size=(P, periods, n))
    heading = rng.uniform(-np.pi, np.pi, size=(P, periods, n))
    return np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=-1)


@pytest.mark.parametrize("case", GRAD_CASES, ids=[f"dc{d:g}-{t}-N{p}" for d, t, p in GRAD_CASES])
def test_soft_q_gradient_matches_central_differences(x64, case):
    """d Q_soft / d v along random directions equals (Q(v + h d) - Q(v - h d)) / 2h, for every
    candidate. Would catch: a stop_gradient in the soft path, a wrong chain rule through the
    soft choice, the consensus or the terminal cost (that the soft path does use its edges is
    ``test_soft_q_tends_to_the_hard_q``'s)."""
    comm_range, terminal, periods = case
    sc = make_scenario(comm_range=comm_range, reward="pos_cov_trace", terminal=terminal)
    f = _values(sc, Soft(jnp.asarray(1.5), jnp.asarray(0.3)))
    rng = np.random.default_rng(11)
    v = jnp.asarray(_velocities(rng, 3, periods))
    g = jax.grad(lambda x: jnp.sum(f(x)))(v)
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.max(jnp.abs(g))) > 0
    h = 1e-5
    d = jnp.asarray(rng.normal(size=v.shape))  # one random direction per candidate
    fd = (f(v + h * d) - f(v - h * d)) / (2 * h)
    ad = jnp.sum(g * d, axis=(1, 2, 3))
    np.testing.assert_allclose(np.asarray(ad), np.asarray(fd), rtol=1e-5, atol=1e-6)


def test_soft_q_tends_to_the_hard_q(x64):
    """With the edge 1e-7 m and the choice temperature 1e-7 the soft Q-value equals the hard one
    (relative 1e-9), while at the default edge (2 m) it differs: the soft path does change the
    FoV and the choice, and its limit is the planner's Q-value. Both paths, both rewards."""
    rng = np.random.default_rng(3)
    v = jnp.asarray(_velocities(rng, 3, 1))  # P = 3: the gradient test's eager shapes
    for comm_range, reward in ((200.0, "pos_cov_trace"), (22.0, "info_trace")):
        sc = make_scenario(comm_range=comm_range, reward=reward, terminal="mwtp")
        hard = np.asarray(_values(sc, None)(v))
        tiny = np.asarray(_values(sc, Soft(jnp.asarray(1e-7), jnp.asarray(1e-7)))(v))
        wide = np.asarray(_values(sc, Soft(jnp.asarray(2.0), jnp.asarray(0.2)))(v))
        np.testing.assert_allclose(tiny, hard, rtol=1e-9, atol=1e-9)
        assert np.max(np.abs(wide - hard) / np.abs(hard)) > 1e-3


def test_choice_weights_are_a_softmax_over_the_eligible_options():
    """A numpy softmax: eligible options only, one-hot at a small temperature, zeros when
    nothing is eligible."""
    score = jnp.asarray([[1.0, 3.0, 2.0], [0.5, 0.1, 0.2]])
    log_ok = jnp.log(jnp.asarray([[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]]))
    w = np.asarray(choice_weights(score, log_ok, 0.5, axis=1))
    e = np.exp(np.array([1.0, 2.0]) / 0.5)
    np.testing.assert_allclose(w[0], [e[0] / e.sum(), 0.0, e[1] / e.sum()], rtol=1e-6)
    np.testing.assert_array_equal(w[1], 0.0)
    np.testing.assert_allclose(
        np.asarray(choice_weights(score, log_ok, 1e-4, axis=1))[0], [0, 0, 1]
    )


def test_a_track_outside_d0_loses_the_soft_choice_as_the_edge_shrinks():
    """The soft "near" choice at the annealed widths: a track 5 m outside ``d0`` but 10x more
    uncertain than one inside must lose as edge and temperature shrink together (the
    eligibility inside the temperature). Would catch the eligibility multiplied outside the
    softmax, where the ratio edge / temperature, constant under the annealing, lets the
    uncertain outsider win at every width."""
    d0 = 30.0
    dist = jnp.asarray([20.0, 35.0])
    score = -jnp.log(jnp.asarray([10.0, 1.0]))  # -log tr(Omega): the outsider is uncertain
    last = []
    for edge, choice in ((2.0, 0.2), (0.25, 0.025), (0.05, 0.005)):
        w = np.asarray(choice_weights(score, log_within(dist, d0, edge), choice, axis=0))
        last.append(w[0])
    assert last[1] > 0.999 and last[2] > 0.999999
    assert last[0] < last[1]


def _planner(**kw):
    return dataclasses.replace(make_scenario(), planner=dataclasses.replace(PlannerConfig(), **kw))


@pytest.mark.jitted
def test_gradient_optimiser_reaches_the_projected_maximum_and_keeps_the_best_seed():
    """On -|v - c|^2 per agent (c outside the speed disc for agent 0, inside for agent 1) the
    ascent ends at the projection of c onto the discs; it never reports less than its seeds;
    ``de+gradient`` is never below DE alone with the same key. Would catch: a projection onto
    the wrong set, a sign error (descent), Adam's bias correction missing (too small first
    steps), the seeds not scored, a DE result lost by the combination."""
    c = jnp.asarray([[9.0, 0.0], [1.0, -2.0]])
    v_max = jnp.asarray([5.0, 4.0])

    def values(v, soft=None):
        return -jnp.sum((v - c) ** 2, axis=(-2, -1))

    lower, upper = de.polar_bounds(v_max, 2, heading_center=jnp.zeros(2))
    seeds = de.velocity_to_polar(jnp.asarray([[[0.0, 3.0], [-3.0, 0.0]]]), heading_center=0.0)
    settings = de.DESettings(population=8, generations=3)
    key = jax.random.PRNGKey(0)
    sc = _planner(optimizer="gradient", gradient_steps=60, gradient_lr=0.1, gradient_starts=3)

    def with_planner(**kw):
        return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **kw))

    short = with_planner(gradient_steps=3)
    combined = with_planner(optimizer="de+gradient", gradient_steps=2)
    de_only = with_planner(optimizer="de")

    @jax.jit  # the four optimisations in one compiled program
    def run(k):
        return tuple(
            optimize.maximize(k, values, lower, upper, settings, s, seeds=seeds)
            for s in (sc, short, combined, de_only)
        )

    r, r_jit, both, alone = run(key)
    with jax.disable_jit():  # the optimiser's jitted and eager results agree
        r_eager = optimize.maximize(key, values, lower, upper, settings, short, seeds=seeds)
    np.testing.assert_allclose(np.asarray(r_jit.best_v), np.asarray(r_eager.best_v), atol=1e-5)
    np.testing.assert_allclose(np.asarray(r.best_v), [[5.0, 0.0], [1.0, -2.0]], atol=0.05)
    assert float(r.best_f) >= float(r.seed_f[0]) and r.seed_f.shape == (1,)
    np.testing.assert_allclose(float(r.seed_f[0]), float(values(de.polar_to_velocity(seeds))[0]))
    assert float(both.best_f) >= float(alone.best_f)


def test_soft_edge_final_above_the_edge_is_refused():
    with pytest.raises(ConfigError, match="soft_edge_final.*allowed"):
        PlannerConfig(soft_edge=1.0, soft_edge_final=2.0)
    with pytest.raises(ConfigError, match="optimizer"):
        PlannerConfig(optimizer="adam")


def test_a_custom_reward_with_the_soft_q_is_refused_by_name(x64):
    """The reference rollout (custom rewards) has no soft form: the error names the setting."""
    sc = make_scenario()
    with pytest.raises(ValueError, match="planner.optimizer = 'de'"):
        plan_values_from_samples(
            jnp.asarray(TRAJS),
            None,
            plan_inputs(sc),
            jnp.zeros((1, 1, 3, 2)),
            None,
            sc,
            reward=lambda *a: 0.0,
            soft=Soft(jnp.asarray(1.0), jnp.asarray(0.2)),
        )
