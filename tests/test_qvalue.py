"""Tests of jaxmtt.planning.qvalue: the Q-value of ``docs/planning.md`` against numpy.

The numpy reference (``tests/references/numpy_qvalue.py``, also ``benchmarks/bench_q.py``'s
numpy baseline) is written from the spec, vectorised over candidates x samples, agents and
tracks, with its own camera noise, FoV, occlusion, proximity graph, consensus weights, base
policy and NCV model.

The world is the built-in ``parking`` scenario (3 heterogeneous agents, vegetation rectangles)
shrunk to ``P = 3`` candidates, ``S = 4`` samples and a horizon of 3, with a 4-slot belief: one
invalid slot (a filler that sits on top of agent 1, so that a masking bug changes the numbers),
one track under the vegetation rectangle ``y in [17, 23]`` that candidate 1 flies agent 0 over,
and a communication range of 22 m for which the fleet's graph is a path (0 - 1 - 2), not complete.

Both implementations of the ``information`` fidelity are compared with numpy: ``reference``
and ``fused`` (skipped until ``jaxmtt/planning/fused.py`` exists). With ``d_c = 200`` the fused
code takes its complete-graph shortcut (one shared belief), with 22 or 30 m and with ``L = 0`` its
per-agent path.

These comparisons run eagerly (``jax.disable_jit()``, from conftest) in float64; one eager call
of a new shape costs 10-20 s of per-primitive compilation, the later ones a fraction of a second,
so every eager case shares one shape. The compiled entry point is ``@pytest.mark.jitted``. The
tracker fidelity has its own tests (``tests/test_imagined.py``).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from references import numpy_qvalue as ref

from jaxmtt.config.toml_io import load_scenario
from jaxmtt.fleet import fleet_params
from jaxmtt.planning.base_policy import base_velocity
from jaxmtt.planning.belief import Belief, period_model, sample_trajectories
from jaxmtt.planning.qvalue import (
    PlanInputs,
    consensus_matrix,
    q_values,
    q_values_from_samples,
)

BASE = load_scenario("parking")
S, N = 4, 3  # samples, horizon
START = np.array([a.start for a in BASE.agents])  # (25, 10), (20, 31), (10, 50)

#: Belief slots: 0 near agent 0; 1 INVALID filler on agent 1 (huge covariance: the base policy
#: would pick it and the camera would see it if the mask were ignored); 2 under the vegetation
#: rectangle (10..65, 17..23); 3 near agent 1 (inside the test polygon when one is added).
MEAN = np.array(
    [
        [27.0, 5.0, 1.0, 1.0],
        [20.0, 31.0, 0.0, 0.0],
        [30.0, 20.0, 0.5, 0.0],
        [22.0, 35.0, -1.0, 0.5],
    ]
)
VALID = np.array([True, False, True, True])


def _cov() -> np.ndarray:
    rng = np.random.default_rng(7)
    scales = np.array([[4.0, 4.0, 1.0, 1.0], [100, 100, 100, 100], [1.0, 0.5, 0.3, 0.3]])
    scales = np.concatenate([scales, [[6.0, 3.0, 2.0, 1.0]]])
    out = []
    for s in scales:
        A = rng.normal(size=(4, 4)) * 0.3
        out.append(np.diag(s) + A @ A.T)  # correlated, SPD
    return np.array(out)


COV = _cov()

#: Candidate joint first actions [P, n, 2]: hover; agent 0 north over the vegetation (its FoV
#: then covers the occluded track 2); a too-fast command for agent 0 (norm 11.3, clipped to 5).
U = np.array(
    [
        [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
        [[0.0, 5.0], [3.0, 0.0], [0.0, -4.0]],
        [[8.0, 8.0], [-1.0, 2.0], [2.0, -2.0]],
    ]
)

#: A non-convex occluding polygon around track 3 (notch vertex at (22, 35)).
POLY = ((17.0, 31.0), (26.0, 31.0), (26.0, 40.0), (22.0, 35.0), (17.0, 40.0))


def make_scenario(
    *,
    reward="info_trace",
    weights="paper",
    iterations=5,
    comm_range=200.0,
    sign="toward",
    polygons=(),
    fidelity="information",
    sim=None,
    tracker=None,
    d0=None,
    **planner,
):
    pl = dataclasses.replace(
        BASE.planner,
        samples=S,
        horizon=N,
        reward=reward,
        fidelity=fidelity,
        base_policy_sign=sign,
        **planner,
    )
    cs = dataclasses.replace(
        BASE.consensus, comm_range=comm_range, iterations=iterations, weights=weights
    )
    agents = BASE.agents
    if d0 is not None:  # a base-policy radius for every agent
        agents = tuple(dataclasses.replace(a, d0=d0) for a in agents)
    return dataclasses.replace(
        BASE,
        agents=agents,
        planner=pl,
        consensus=cs,
        map=dataclasses.replace(BASE.map, polygons=polygons),
        sim=dataclasses.replace(BASE.sim, **(sim or {})),
        tracker=dataclasses.replace(BASE.tracker, **(tracker or {})),
    )


def numpy_trajectories(seed: int, n_samples: int = S, horizon: int = N) -> np.ndarray:
    """Samples [S, N + 1, T, 4] drawn with numpy (x(0) ~ N(m, P), x(k+1) = F x(k) + w)."""
    rng = np.random.default_rng(seed)
    F, Q = ref.ncv(BASE.sim.dt * BASE.sim.steps_per_epoch, BASE.target_sigma_a)
    LQ = np.linalg.cholesky(Q)
    out = np.zeros((n_samples, horizon + 1, len(MEAN), 4))
    for s in range(n_samples):
        for t in range(len(MEAN)):
            x = MEAN[t] + np.linalg.cholesky(COV[t]) @ rng.normal(size=4)
            out[s, 0, t] = x
            for k in range(horizon):
                x = F @ x + LQ @ rng.normal(size=4)
                out[s, k + 1, t] = x
    return out


TRAJS = numpy_trajectories(0)


def numpy_fine_trajectories(seed: int) -> np.ndarray:
    """Samples at the sensing rate ``[S, N * m + 1, T, 4]`` (``reward_every = "sensing_step"``)."""
    rng = np.random.default_rng(seed)
    m = BASE.sim.steps_per_epoch
    F, Q = ref.ncv(BASE.sim.dt, BASE.target_sigma_a)
    LQ = np.linalg.cholesky(Q)
    out = np.zeros((S, N * m + 1, len(MEAN), 4))
    for s in range(S):
        for t in range(len(MEAN)):
            x = MEAN[t] + np.linalg.cholesky(COV[t]) @ rng.normal(size=4)
            out[s, 0, t] = x
            for k in range(N * m):
                x = F @ x + LQ @ rng.normal(size=4)
                out[s, k + 1, t] = x
    return out


TRAJS_FINE = numpy_fine_trajectories(1)


def plan_inputs(scenario, dtype=jnp.float64) -> PlanInputs:
    belief = Belief(jnp.asarray(MEAN, dtype), jnp.asarray(COV, dtype), jnp.asarray(VALID))
    return PlanInputs(belief, jnp.asarray(START, dtype), fleet_params(scenario, dtype))


def numpy_q(scenario, trajs=TRAJS, candidates=U) -> np.ndarray:
    return ref.q_values(trajs, MEAN, COV, VALID, START, candidates, scenario)


# (reward, weights, L, comm_range, sign, polygons)
_CFGS = [
    ("paper", 5, 200.0),
    ("paper", 5, 22.0),
    ("metropolis", 5, 200.0),
    ("metropolis", 5, 22.0),
    ("paper", 0, 22.0),
]
CASES = [(r, w, L, d, "toward", ()) for r in ("info_trace", "pos_cov_trace") for w, L, d in _CFGS]
CASES += [
    ("info_trace", "metropolis", 1, 22.0, "toward", ()),
    ("info_trace", "metropolis", 5, 22.0, "paper", (POLY,)),
    ("pos_cov_trace", "paper", 5, 30.0, "paper", (POLY,)),
]
CASE_IDS = [f"{r}-{w}-L{L}-dc{d:g}-{s}{'-poly' if p else ''}" for r, w, L, d, s, p in CASES]


def _case_scenario(case):
    reward, weights, L, d_c, sign, polys = case
    return make_scenario(
        reward=reward, weights=weights, iterations=L, comm_range=d_c, sign=sign, polygons=polys
    )


# ---------------------------------------------------------------------------------------------
# the test world is what it claims to be
# ---------------------------------------------------------------------------------------------


def test_world_exercises_occlusion_masking_and_incomplete_graph():
    # the 22 m graph at the start is the path 0 - 1 - 2 (agents 0 and 2 are 42.7 m apart)
    W = ref.weights(START, 22.0, "paper")
    assert W[0, 2] == 0 and W[0, 1] > 0 and W[1, 2] > 0
    # candidate 1 puts agent 0 at (25, 15): track 2 lies in its FoV and is occluded in some
    # sample; the occlusion changes the Q of that candidate
    p0 = START[0] + U[1, 0]
    rects = BASE.map.rects
    hits = [
        ref.in_fov(p0, TRAJS[s, 1, 2, :2], BASE.agents[0].sensor.fov)
        and ref.occluded(rects, (), TRAJS[s, 1, 2, :2])
        for s in range(S)
    ]
    assert any(hits)
    sc = make_scenario()
    open_map = dataclasses.replace(sc, map=dataclasses.replace(sc.map, rects=()))
    assert abs(numpy_q(open_map)[1] - numpy_q(sc)[1]) > 1e-3 * abs(numpy_q(sc)[1])
    # the polygon occludes some of track 3's samples, not all
    inside = [ref.in_polygon(POLY, TRAJS[s, k, 3, :2]) for s in range(S) for k in range(1, N + 1)]
    assert any(inside) and not all(inside)
    # the numpy NCV model is the library's period model
    F, Q = period_model(BASE)
    Fr, Qr = ref.ncv(1.0, BASE.target_sigma_a)
    np.testing.assert_allclose(F, Fr, atol=1e-15)
    np.testing.assert_allclose(Q, Qr, atol=1e-15)


@pytest.mark.parametrize("kind", ["paper", "metropolis"])
@pytest.mark.parametrize("L", [0, 1, 5])
def test_consensus_matrix_matches_numpy(x64, kind, L):
    pos = START + np.array([[0.0, 5.0], [3.0, 0.0], [0.0, -4.0]])
    got = consensus_matrix(jnp.asarray(pos), 22.0, kind, L)
    np.testing.assert_allclose(
        np.asarray(got), ref.consensus_matrix(pos, 22.0, kind, L), rtol=1e-12
    )


# ---------------------------------------------------------------------------------------------
# information fidelity: library vs numpy reference
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_reference_matches_numpy(x64, case):
    sc = _case_scenario(case)
    got = q_values_from_samples(
        jnp.asarray(TRAJS), None, plan_inputs(sc), jnp.asarray(U), sc, impl="reference"
    )
    want = numpy_q(sc)
    assert np.all(np.isfinite(want))
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5)


@pytest.mark.parametrize("case", CASES, ids=CASE_IDS)
def test_fused_matches_numpy(x64, case):
    sc = _case_scenario(case)
    got = q_values_from_samples(
        jnp.asarray(TRAJS), None, plan_inputs(sc), jnp.asarray(U), sc, impl="fused"
    )
    np.testing.assert_allclose(np.asarray(got), numpy_q(sc), rtol=1e-5)


@pytest.mark.jitted
@pytest.mark.parametrize("case", [CASES[1], CASES[-1]], ids=[CASE_IDS[1], CASE_IDS[-1]])
def test_fused_matches_reference_in_float32_jitted(case):
    """The closed loop plans in float32, compiled: there the fused kernel (Woodbury covariance
    form, one shared belief where it can) and the reference (information form per agent) must
    still agree, to float32 rounding of sums of traces."""
    sc = _case_scenario(case)
    inputs = plan_inputs(sc, jnp.float32)
    trajs, u = jnp.asarray(TRAJS, jnp.float32), jnp.asarray(U, jnp.float32)
    q = jax.jit(q_values_from_samples, static_argnames=("scenario", "impl"))
    fused = np.asarray(q(trajs, None, inputs, u, scenario=sc, impl="fused"))
    refq = np.asarray(q(trajs, None, inputs, u, scenario=sc, impl="reference"))
    assert fused.dtype == np.float32 and np.all(np.isfinite(fused))
    np.testing.assert_allclose(fused, refq, rtol=2e-4)
    # and both stay within float32 rounding of the float64 numpy reference
    np.testing.assert_allclose(fused, numpy_q(sc), rtol=2e-4)


#: Exact edge geometry (same shapes as above): candidate 1 puts agent 1 at (23, 33), exactly on
#: sample 0's track 3 (R at distance 0: r = r0, bearing 0); sample 1's track 0 sits on agent 0's
#: FoV boundary (|dx| = fov / 2, included) for the candidates that leave agent 0's x at 25; sample
#: 2's track 2 on the vegetation boundary y = 17 (included: occluded).
U_EDGE = U.copy()
U_EDGE[1, 1] = (3.0, 2.0)
TRAJS_EDGE = TRAJS.copy()
TRAJS_EDGE[0, 1, 3, :2] = (23.0, 33.0)
TRAJS_EDGE[1, 1, 0, :2] = (35.0, 10.0)
TRAJS_EDGE[2, 1, 2, :2] = (30.0, 17.0)


@pytest.mark.parametrize("impl", ["reference", "fused"])
@pytest.mark.parametrize("reward", ["info_trace", "pos_cov_trace"])
def test_edge_geometry_matches_numpy(x64, impl, reward):
    sc = make_scenario(reward=reward, comm_range=22.0, weights="metropolis")
    assert np.all(START[1] + U_EDGE[1, 1] == TRAJS_EDGE[0, 1, 3, :2])  # distance exactly 0
    assert ref.in_fov(START[0], TRAJS_EDGE[1, 1, 0], BASE.agents[0].sensor.fov)
    assert ref.occluded(BASE.map.rects, (), TRAJS_EDGE[2, 1, 2])
    got = q_values_from_samples(
        jnp.asarray(TRAJS_EDGE), None, plan_inputs(sc), jnp.asarray(U_EDGE), sc, impl=impl
    )
    want = ref.q_values(TRAJS_EDGE, MEAN, COV, VALID, START, U_EDGE, sc)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5)


#: Planner settings beyond the paper's (terminal cost, central fusion, alpha model, search), on
#: the shared (d_c = 200) and the per-agent (d_c = 22) paths of the fused kernel.
EXTRA = [
    dict(terminal="mwtp", mwtp_gamma=0.5),
    dict(terminal="mwtp", mwtp_gamma=0.05, rollout_alpha="cancel"),
    dict(rollout_fusion="central"),
    dict(rollout_fusion="central", terminal="mwtp", rollout_alpha="cancel"),
    dict(search="none", d0=6.0),
    dict(search="uncertain", d0=6.0),
    dict(reward_every="sensing_step", terminal="mwtp"),
]
#: Both paths of the fused kernel (d_c = 200: shared belief, 22: per agent) for the settings
#: they implement separately; central fusion always takes the shared path and the base policy's
#: search is one function for both, so those run once.
_BOTH_PATHS = (0, 1, 6)
EXTRA_CASES = [("pos_cov_trace", d, EXTRA[i]) for i in _BOTH_PATHS for d in (200.0, 22.0)]
EXTRA_CASES += [("pos_cov_trace", 22.0, EXTRA[i]) for i in (2, 3, 4, 5)]
EXTRA_CASES += [("info_trace", 200.0, EXTRA[3]), ("info_trace", 22.0, EXTRA[1])]
EXTRA_IDS = [
    f"{r}-dc{d:g}-" + "-".join(f"{k}={v}" for k, v in kw.items()) for r, d, kw in EXTRA_CASES
]
#: (impl, case): the reference is one implementation for both graphs, so its sensing-rate case
#: (three times the imagined steps, the slowest eager test) runs once, on the per-agent graph
EXTRA_RUNS = [
    (impl, case, i)
    for impl in ("reference", "fused")
    for case, i in zip(EXTRA_CASES, EXTRA_IDS, strict=True)
    if not (impl == "reference" and "sensing_step" in i and "dc200" in i)
]


@pytest.mark.parametrize(
    ("impl", "case"), [(a, b) for a, b, _ in EXTRA_RUNS], ids=[f"{a}-{i}" for a, _, i in EXTRA_RUNS]
)
def test_planner_settings_match_numpy(x64, impl, case):
    reward, d_c, kw = case
    sc = make_scenario(reward=reward, comm_range=d_c, weights="metropolis", **kw)
    trajs = TRAJS_FINE if kw.get("reward_every") == "sensing_step" else TRAJS
    got = q_values_from_samples(
        jnp.asarray(trajs), None, plan_inputs(sc), jnp.asarray(U), sc, impl=impl
    )
    want = numpy_q(sc, trajs)
    assert np.all(np.isfinite(want))
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-5)


def test_planner_settings_change_the_numbers(x64):
    # each setting of EXTRA changes Q in the test world (the comparisons above are not vacuous)
    plain = numpy_q(make_scenario(reward="pos_cov_trace", comm_range=22.0))
    for kw in EXTRA:
        if "reward_every" in kw:
            continue  # other samples, other shape: compared with numpy above
        other = numpy_q(make_scenario(reward="pos_cov_trace", comm_range=22.0, **kw))
        assert np.max(np.abs(other - plain)) > 1e-6 * np.max(np.abs(plain)), kw


def test_mwtp_matches_hand_computation():
    # two agents 10 m apart on the x axis, FoV 4 m; three visible targets outside both FoVs
    agents = np.array([[0.0, 0.0], [10.0, 0.0]])
    y = np.array([[0.0, 6.0], [1.0, 0.0], [10.0, 3.0]])
    traces = np.array([10.0, 50.0, 20.0])
    visible = np.array([True, True, True])
    fov = [4.0, 4.0]
    # order 1 (50), 2 (20), 0 (10): target 1 (1 m inside agent 0's FoV? |dx| = 1 <= 2: seen!)
    got = ref.mwtp(y, visible, traces, agents, fov, 0.5)
    # target 1 is in agent 0's FoV: no penalty. Target 2 -> agent 1 (3 m): 0.5 * 3 * 20 = 30.
    # target 0 -> agent 0 (6 m, nothing given yet) vs agent 1 (11.66 + 3): 0.5 * 6 * 10 = 30.
    assert got == pytest.approx(60.0)
    from jaxmtt.planning.rollout_model import mwtp_penalty

    lib = mwtp_penalty(
        jnp.asarray(y[:, 0]),
        jnp.asarray(y[:, 1]),
        jnp.asarray(visible),
        jnp.asarray(traces),
        jnp.asarray(agents[:, 0]),
        jnp.asarray(agents[:, 1]),
        jnp.asarray(fov) / 2,
        0.5,
    )
    assert float(lib) == pytest.approx(60.0)
    # the distance already given counts: both targets beside agent 0, agent 1 far
    y2 = np.array([[0.0, 5.0], [0.0, -5.0]])
    tr2 = np.array([4.0, 2.0])
    # target 0 -> agent 0 (5 m); target 1: agent 0 has 5 + 5 = 10 < agent 1's 11.18 -> agent 0
    assert ref.mwtp(y2, [True, True], tr2, agents, fov, 1.0) == pytest.approx(5 * 4 + 5 * 2)
    far = np.array([[0.0, 0.0], [3.0, -9.0]])  # agent 1 at 4.24 from target 1: it takes it
    want = 5 * 4 + math.hypot(3.0, 4.0) * 2
    assert ref.mwtp(y2, [True, True], tr2, far, fov, 1.0) == pytest.approx(want)
    lib2 = mwtp_penalty(
        jnp.asarray(y2[:, 0]),
        jnp.asarray(y2[:, 1]),
        jnp.asarray([True, True]),
        jnp.asarray(tr2),
        jnp.asarray(far[:, 0]),
        jnp.asarray(far[:, 1]),
        jnp.asarray(fov) / 2,
        1.0,
    )
    assert float(lib2) == pytest.approx(want)


@pytest.mark.parametrize("reward", ["info_trace", "pos_cov_trace"])
def test_both_rewards_prefer_seeing_the_uncertain_target(x64, reward):
    # an uncertain track straight ahead of agent 0: flying to it must score higher than flying
    # away, for both reward signs (Q is maximised; pos_cov_trace is minus a cost)
    # The shapes of the comparisons above (4 belief slots, 3 candidates), whose eager programs
    # this reuses: one valid track; the 3 invalid slots sit far from everything, certain.
    sc = make_scenario(reward=reward, comm_range=200.0)
    mean = np.array([[25.0, 0.0, 0.0, 0.0]] + [[1e3, 1e3, 0.0, 0.0]] * 3)
    cov = np.stack([np.diag([30.0, 30.0, 1.0, 1.0])] + [1e-2 * np.eye(4)] * 3)
    belief = Belief(jnp.asarray(mean), jnp.asarray(cov), jnp.asarray([True, False, False, False]))
    inputs = PlanInputs(belief, jnp.asarray(START), fleet_params(sc, jnp.float64))
    # agent 0 at (25, 10): toward (0, -5) ends at (25, 5), the target 5 m below; away ends at 15
    # (the third candidate, hovering, only fills the shape)
    cands = np.zeros((3, 3, 2))
    cands[0, 0] = (0.0, -5.0)
    cands[1, 0] = (0.0, 5.0)
    trajs = np.repeat(mean[None, None], N + 1, axis=1).repeat(S, axis=0)  # the targets stand
    q = np.asarray(q_values_from_samples(jnp.asarray(trajs), None, inputs, jnp.asarray(cands), sc))
    assert q[0] > q[1], q


@pytest.mark.parametrize("sign", ["toward", "paper"])
def test_base_velocity_matches_numpy(x64, sign):
    rng = np.random.default_rng(3)
    tau, v0, d0 = 1.0, 5.0, 12.0
    for trial in range(6):
        p = rng.uniform(-5, 5, size=2)
        tracks = rng.uniform(-15, 15, size=(5, 2))
        traces = rng.uniform(0.1, 2.0, size=5)
        valid = rng.uniform(size=5) < 0.7
        if trial == 0:
            tracks[1] = p + (0.3, -0.2)  # within v0 * tau: the no-overshoot speed
            traces[1], valid[1] = 0.01, True
        if trial == 1:
            tracks[2] = p  # on top of the chosen track: hover
            traces[2], valid[2] = 0.01, True
        if trial == 2:
            valid[:] = False  # nothing eligible: hover
        if trial == 3:
            tracks[valid] = p + 20.0  # nothing within d0: search flies to the most uncertain
        for search in ("uncertain", "none"):
            got = base_velocity(
                jnp.asarray(p),
                jnp.asarray(tracks),
                jnp.asarray(traces),
                jnp.asarray(valid),
                v0=v0,
                d0=d0,
                period=tau,
                sign=sign,
                search=search,
            )
            want = ref.base_velocity(p, tracks, traces, valid, v0, d0, tau, sign, search)
            np.testing.assert_allclose(np.asarray(got), want, rtol=1e-12, atol=1e-12)
            if trial == 3:
                moving = np.linalg.norm(np.asarray(got)) > 0
                assert moving == (search == "uncertain")


@pytest.mark.parametrize("sign", ["toward", "paper"])
def test_base_policy_entries_broadcast_equal_base_velocity(x64, sign):
    """The fused kernel's base policy (``choose_track`` over the track axis of ``[n, T, B]``,
    ``base_velocity_entries`` with the reciprocal) equals ``base_velocity`` per agent and
    batch member (its division form) to rounding, and numpy's rule."""
    from jaxmtt.planning.base_policy import base_velocity_entries, choose_track

    rng = np.random.default_rng(8)
    n, T, B, tau = 2, 5, 4, 1.0
    v0, d0 = np.array([5.0, 3.0]), np.array([12.0, 4.0])
    p = rng.uniform(-5, 5, size=(n, B, 2))
    tracks = rng.uniform(-15, 15, size=(T, B, 2))
    tracks[1, 0] = p[0, 0] + (0.3, -0.2)  # within v0 * tau: the no-overshoot speed
    tracks[2, 1] = p[1, 1]  # on top of the track
    traces = rng.uniform(0.1, 2.0, size=(T, B))
    traces[1, 0] = traces[2, 1] = 0.01
    valid = np.array([True, True, True, False, True])
    dx = jnp.asarray(tracks[None, :, :, 0] - p[:, None, :, 0])  # [n, T, B]
    dy = jnp.asarray(tracks[None, :, :, 1] - p[:, None, :, 1])
    dist = jnp.sqrt(dx * dx + dy * dy)
    traces_b = jnp.asarray(traces)[None]
    eligible = jnp.asarray(valid)[None, :, None]
    for search in ("uncertain", "none"):
        pick, has = choose_track(dist, traces_b, eligible, d0[:, None, None], search, axis=1)
        onehot = np.arange(T)[None, :, None] == np.asarray(pick)[:, None, :]
        sdx = jnp.asarray(np.sum(np.where(onehot, dx, 0.0), axis=1))
        sdy = jnp.asarray(np.sum(np.where(onehot, dy, 0.0), axis=1))
        sd = jnp.sqrt(sdx * sdx + sdy * sdy)
        vx, vy = base_velocity_entries(sdx, sdy, sd, has, jnp.asarray(v0)[:, None], tau, sign)
        for i in range(n):
            for b in range(B):
                pos, trk, tr = p[i, b], tracks[:, b], traces[:, b]
                kw = dict(v0=v0[i], d0=d0[i], period=tau, sign=sign, search=search)
                args = (jnp.asarray(pos), jnp.asarray(trk), jnp.asarray(tr), jnp.asarray(valid))
                want = np.asarray(base_velocity(*args, **kw))
                got = np.array([vx[i, b], vy[i, b]])
                np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
                numpy_rule = ref.base_velocity(pos, trk, tr, valid, v0[i], d0[i], tau, sign, search)
                np.testing.assert_allclose(want, numpy_rule, rtol=1e-12, atol=1e-12)
    assert np.any(np.asarray(vx) != 0) and np.any(np.asarray(vx) == 0)


def test_candidates_are_distinguished(x64):
    # the Q-values of the three candidates differ (the comparison above is not vacuous)
    q = numpy_q(make_scenario(comm_range=22.0))
    assert np.min(np.abs(np.diff(np.sort(q)))) > 1e-4 * np.max(np.abs(q))


# ---------------------------------------------------------------------------------------------
# common random numbers
# ---------------------------------------------------------------------------------------------


def test_common_random_numbers(x64):
    sc = make_scenario(comm_range=22.0)
    inputs = plan_inputs(sc)
    key = jax.random.key(11)
    U2 = np.stack([U[2] + 1.0, U[1], -U[0] - 2.0])  # shares candidate U[1], at another index
    q1 = np.asarray(q_values(key, inputs, jnp.asarray(U), sc, impl="reference"))
    q2 = np.asarray(q_values(key, inputs, jnp.asarray(U2), sc, impl="reference"))
    np.testing.assert_allclose(q2[1], q1[1], rtol=1e-12)
    assert abs(q2[0] - q1[2]) > 1e-6 * abs(q1[2])  # a different candidate: a different Q
    q3 = np.asarray(q_values(jax.random.key(12), inputs, jnp.asarray(U), sc, impl="reference"))
    assert np.all(np.abs(q3 - q1) > 1e-6 * np.abs(q1))
    # q_values is q_values_from_samples on the decision's samples; numpy agrees on them too
    trajs = sample_trajectories(
        jax.random.split(key)[0], inputs.belief, S, N, *(jnp.asarray(a) for a in period_model(sc))
    )
    np.testing.assert_allclose(q1, numpy_q(sc, np.asarray(trajs)), rtol=1e-5)


# ---------------------------------------------------------------------------------------------
# Monte Carlo samples of the belief
# ---------------------------------------------------------------------------------------------


def test_sample_trajectories_moments(x64):
    n_s, horizon, k_se = 20_000, 3, 5.0
    tau = BASE.sim.dt * BASE.sim.steps_per_epoch
    F, Q = ref.ncv(tau, BASE.target_sigma_a)
    belief = Belief(jnp.asarray(MEAN), jnp.asarray(COV), jnp.asarray(VALID))
    x = np.asarray(
        sample_trajectories(jax.random.key(5), belief, n_s, horizon, jnp.asarray(F), jnp.asarray(Q))
    )
    assert x.shape == (n_s, horizon + 1, len(MEAN), 4)
    FN = np.linalg.matrix_power(F, horizon)
    for t in range(len(MEAN)):
        m_N = FN @ MEAN[t]
        P_N = FN @ COV[t] @ FN.T
        for k in range(horizon):
            Fk = np.linalg.matrix_power(F, k)
            P_N = P_N + Fk @ Q @ Fk.T
        for k, m, P in ((0, MEAN[t], COV[t]), (horizon, m_N, P_N)):
            xs = x[:, k, t]
            se_m = np.sqrt(np.diag(P) / n_s)
            assert np.all(np.abs(xs.mean(axis=0) - m) <= k_se * se_m), (t, k)
            se_P = np.sqrt((P**2 + np.outer(np.diag(P), np.diag(P))) / n_s)
            assert np.all(np.abs(np.cov(xs, rowvar=False) - P) <= k_se * se_P), (t, k)


# ---------------------------------------------------------------------------------------------
# the compiled entry point
# ---------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_jit_q_values_matches_unjitted(x64):
    impl = "fused"  # the planner's hot path
    sc = make_scenario(comm_range=22.0, weights="metropolis", reward="pos_cov_trace")
    inputs = plan_inputs(sc)
    key = jax.random.key(21)
    f = jax.jit(q_values, static_argnames=("scenario", "impl"))
    got = np.asarray(f(key, inputs, jnp.asarray(U), scenario=sc, impl=impl))
    with jax.disable_jit():
        want = np.asarray(q_values(key, inputs, jnp.asarray(U), sc, impl=impl))
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert np.all(np.isfinite(got))
