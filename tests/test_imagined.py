"""The tracker fidelity's imagined tracker (``jaxmtt.planning.imagined``) against numpy loops.

Numpy references written for these tests, one problem at a time: Williams & Lau's loopy belief
propagation on the likelihood ratios, the exact JPDA marginals by enumerating every joint
association event, the PDA update as the moments of the Gaussian mixture of the hypotheses
(not the combined-innovation form the kernel uses), and the gate, the priority gating and the
association weights of ``jaxmtt.filters.jpda`` / ``jaxmtt.tracks.tracker`` re-derived from the
formulas. The Q-value is checked against the information fidelity in the limit where the two must
agree (every target in view detected, no clutter, no noise, a vanishing clutter density), with a
tolerance derived from the missed-detection probability that the limit leaves.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.config.builtin_scenarios import builtin
from jaxmtt.filters.jpda import gate_threshold
from jaxmtt.fleet import fleet_params
from jaxmtt.planning import imagined
from jaxmtt.planning.belief import Belief
from jaxmtt.planning.qvalue import PlanInputs, draw_samples, q_values_from_samples
from jaxmtt.sensors.camera import CameraParams, noise_cov
from jaxmtt.utils.linalg import Sym2, sym4_from_dense, sym4_to_dense

# ---------------------------------------------------------------------------------------------
# numpy references
# ---------------------------------------------------------------------------------------------


def np_lbp(ratio: np.ndarray, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Williams & Lau's LBP on one ``[T, M]`` problem, element by element."""
    T, M = ratio.shape
    nu = np.ones((T, M))
    for _ in range(iterations):
        mu = np.zeros((T, M))
        for t in range(T):
            for j in range(M):
                others = sum(ratio[t, k] * nu[t, k] for k in range(M) if k != j)
                mu[t, j] = ratio[t, j] / (1.0 + others)
        for t in range(T):
            for j in range(M):
                nu[t, j] = 1.0 / (1.0 + sum(mu[s, j] for s in range(T) if s != t))
    w = ratio * nu
    den = 1.0 + w.sum(axis=1)
    return 1.0 / den, w / den[:, None]


def np_exact(ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact marginals: every joint event (track -> missed or one measurement, injective)."""
    T, M = ratio.shape
    beta = np.zeros((T, M + 1))
    total = 0.0
    for event in itertools.product(range(M + 1), repeat=T):
        used = [j for j in event if j > 0]
        if len(used) != len(set(used)):
            continue
        w = math.prod(ratio[t, j - 1] if j > 0 else 1.0 for t, j in enumerate(event))
        total += w
        for t, j in enumerate(event):
            beta[t, j] += w
    beta /= total
    return beta[:, 0], beta[:, 1:]


def np_pda_update(x, P, R, z, beta0, beta):
    """Mean and covariance of the mixture ``beta0 N(x, P) + sum_j beta_j N(x_j, P_c)``."""
    H = np.eye(2, 4)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    Pc = P - K @ S @ K.T
    comps = [(beta0, x, P)] + [(b, x + K @ (zj - H @ x), Pc) for b, zj in zip(beta, z, strict=True)]
    mean = sum(w * m for w, m, _ in comps)
    cov = sum(w * (C + np.outer(m - mean, m - mean)) for w, m, C in comps)
    return mean, cov


def np_update(x, P, R, z, zvalid, valid, sensor, fov, cfg, iterations, exact):
    """One agent's imagined update of ``T`` tracks with ``M`` measurements (numpy)."""
    T, M = x.shape[0], z.shape[0]
    gamma = -2.0 * math.log1p(-cfg["p_g"])
    d2 = np.zeros((T, M))
    logn = np.zeros((T, M))
    for t in range(T):
        S = P[t, :2, :2] + R[t]
        Si = np.linalg.inv(S)
        for j in range(M):
            v = z[j] - x[t, :2]
            d2[t, j] = v @ Si @ v
            logn[t, j] = -0.5 * d2[t, j] - math.log(2 * math.pi) - 0.5 * math.log(np.linalg.det(S))
    gated = valid[:, None] & zvalid[None, :] & (d2 <= gamma)
    # priority gating: tracks not expected in view (position +- count_sigma sd) or coasting
    # may only take measurements that no other track claims
    sd = np.sqrt(np.stack([P[:, 0, 0], P[:, 1, 1]], axis=1))
    reach = np.abs(x[:, :2] - sensor) + cfg["count_sigma"] * sd
    expected = np.all(reach <= 0.5 * fov, axis=1)
    yielding = ~expected | (P[:, 0, 0] + P[:, 1, 1] > cfg["coast_trace"])
    claimed = np.any(gated & ~yielding[:, None], axis=0)
    gated = gated & ~(yielding[:, None] & claimed[None, :])
    p_d, lam = cfg["p_d"], cfg["clutter_density"]
    ratio = np.where(gated, p_d * np.exp(logn) / (lam * (1 - p_d * cfg["p_g"])), 0.0)
    beta0, beta = np_exact(ratio) if exact else np_lbp(ratio, iterations)
    out = [np_pda_update(x[t], P[t], R[t], z, beta0[t], beta[t]) for t in range(T)]
    return np.array([m for m, _ in out]), np.array([c for _, c in out]), beta0


# ---------------------------------------------------------------------------------------------
# association and update
# ---------------------------------------------------------------------------------------------


def _ratios(rng, n, T, M, B, sparsity=0.3):
    """Random likelihood ratios ``[n, T, M, B]`` over 5 decades, some pairs not gated."""
    r = 10.0 ** rng.uniform(-2, 3, (n, T, M, B))
    return np.where(rng.random((n, T, M, B)) < sparsity, 0.0, r)


@pytest.mark.parametrize("iterations", [0, 1, 5, 20])
def test_lbp_matches_numpy_loop(iterations):
    """Would catch: a wrong leave-one-out sum (own term kept, axes swapped), a missing sweep."""
    rng = np.random.default_rng(1)
    ratio = _ratios(rng, 1, 2, 3, 6)  # 2 tracks, 3 measurements, 6 problems
    b0, b = imagined.associate_lbp(jnp.asarray(ratio, jnp.float32), iterations)
    for k in range(ratio.shape[-1]):
        w0, w = np_lbp(ratio[0, :, :, k], iterations)
        np.testing.assert_allclose(np.asarray(b0)[0, :, k], w0, rtol=2e-5, atol=1e-7)
        np.testing.assert_allclose(np.asarray(b)[0, :, :, k], w, rtol=2e-5, atol=1e-7)


def test_exact_marginals_match_enumeration_and_lbp_is_close_on_weak_coupling():
    rng = np.random.default_rng(2)
    ratio = _ratios(rng, 1, 2, 3, 5)
    log_r = np.log(np.where(ratio > 0, ratio, 1.0))
    b0, b = imagined._associate_exact(jnp.asarray(log_r), jnp.asarray(ratio > 0))
    for k in range(ratio.shape[-1]):
        w0, w = np_exact(ratio[0, :, :, k])
        np.testing.assert_allclose(np.asarray(b0)[0, :, k], w0, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(np.asarray(b)[0, :, :, k], w, rtol=1e-4, atol=1e-6)
    # one measurement per track, far apart (no shared measurement): LBP is exact (the problem
    # in each of 6 batch members: the shape of test_lbp_matches_numpy_loop, compiled once)
    diag = np.zeros((1, 2, 3, 6))
    diag[0, 0, 0], diag[0, 1, 2] = 40.0, 7.0
    lb0, _ = imagined.associate_lbp(jnp.asarray(diag, jnp.float32), 5)
    for k in range(6):
        np.testing.assert_allclose(np.asarray(lb0)[0, :, k], [1 / 41, 1 / 8], rtol=1e-6)


def _random_tracks(rng, shape):
    """SPD covariances ``[*shape, 4, 4]`` and means ``[*shape, 4]``."""
    A = rng.normal(size=(*shape, 4, 4)) * 0.6
    P = A @ np.swapaxes(A, -1, -2) + np.diag([2.0, 2.0, 0.5, 0.5])
    x = rng.normal(size=(*shape, 4)) * 2.0
    return x, P


def test_pda_update_matches_mixture_moments(x64):
    """The combined-innovation update equals the moments of the hypotheses' mixture (2 agents,
    2 tracks, 3 measurements, 6 batch members: the shapes of test_imagined_update_matches_numpy_
    loop, whose update then runs on compiled primitives)."""
    rng = np.random.default_rng(3)
    n, T, M, B = 2, 2, 3, 6
    x, P = _random_tracks(rng, (n, T, B))
    R = np.broadcast_to(np.array([[0.8, 0.2], [0.2, 0.5]]), (n, T, B, 2, 2))
    z = rng.normal(size=(n, M, B, 2)) * 2.0
    beta = rng.dirichlet(np.ones(M + 1), size=(n, T, B))  # [n, T, B, M + 1]
    cov, mean = imagined.jpda_update_entries(
        sym4_from_dense(jnp.asarray(P)),
        tuple(jnp.asarray(x[..., k]) for k in range(4)),
        Sym2(jnp.asarray(R[..., 0, 0]), jnp.asarray(R[..., 0, 1]), jnp.asarray(R[..., 1, 1])),
        jnp.asarray(z[..., 0]),
        jnp.asarray(z[..., 1]),
        jnp.asarray(beta[..., 0]),
        jnp.asarray(np.moveaxis(beta[..., 1:], -1, 2)),  # [n, T, M, B]
    )
    got_P = np.asarray(sym4_to_dense(cov))
    got_x = np.stack([np.asarray(m) for m in mean], axis=-1)
    for i, t, b in itertools.product(range(n), range(T), range(B)):
        wx, wP = np_pda_update(
            x[i, t, b], P[i, t, b], R[i, t, b], z[i, :, b], beta[i, t, b, 0], beta[i, t, b, 1:]
        )
        np.testing.assert_allclose(got_x[i, t, b], wx, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(got_P[i, t, b], wP, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("association", ["lbp", "exact"])
def test_imagined_update_matches_numpy_loop(association, x64):
    """Gate, priority gating, weights, association and update of 2 agents, 2 tracks, 3
    measurements, 6 batch members, against the numpy loop. The measurements sit near the
    tracks so that gating, sharing and the yielding rule all occur."""
    rng = np.random.default_rng(4)
    n, T, M, B = 2, 2, 3, 6
    x, P = _random_tracks(rng, (n, T, B))
    P[:, 1, :3] *= 8.0  # track 1 coasting in some members
    sensor = rng.uniform(-3, 3, (n, B, 2))
    z = x[:, rng.integers(0, T, M)][..., :2] + rng.normal(size=(n, M, B, 2))
    zvalid = rng.random((n, M, B)) < 0.85
    R = np.zeros((n, T, B, 2, 2))
    for i, t, b in itertools.product(range(n), range(T), range(B)):
        R[i, t, b] = np.asarray(noise_cov(sensor[i, b], x[i, t, b, :2] + 5.0, 1.0, 2.0))
    valid = np.array([True, True])
    fov = np.array([12.0, 8.0])
    cfg = dict(p_g=0.99, p_d=0.85, clutter_density=0.01, count_sigma=1.0, coast_trace=25.0)
    model = imagined.ScanModel(
        p_d=0.85,
        noise_scale=1.0,
        clutter_rate=0.0,
        clutter_slots=0,
        tracker_p_d=cfg["p_d"],
        p_g=cfg["p_g"],
        clutter_density=cfg["clutter_density"],
        priority_gating=True,
        count_sigma=cfg["count_sigma"],
        coast_trace=cfg["coast_trace"],
        association=association,
        iterations=5,
    )
    scan = (
        jnp.asarray(z[..., 0]),
        jnp.asarray(z[..., 1]),
        jnp.asarray(zvalid),
        Sym2(*(jnp.asarray(R[..., i, j]) for i, j in ((0, 0), (0, 1), (1, 1)))),
    )
    upd = imagined.imagined_update(
        sym4_from_dense(jnp.asarray(P)),
        tuple(jnp.asarray(x[..., k]) for k in range(4)),
        jnp.asarray(valid)[None, :, None],
        jnp.asarray(sensor[..., 0]),
        jnp.asarray(sensor[..., 1]),
        CameraParams(jnp.asarray(fov), jnp.ones(n), jnp.full(n, 2.0)),
        scan,
        model,
        lambda a, b: jnp.ones(a.shape, bool),
    )
    got_P = np.asarray(sym4_to_dense(upd.cov))
    got_x = np.stack([np.asarray(m) for m in upd.mean], axis=-1)
    shared = 0
    for i, b in itertools.product(range(n), range(B)):
        wx, wP, w0 = np_update(
            x[i, :, b],
            P[i, :, b],
            R[i, :, b],
            z[i, :, b],
            zvalid[i, :, b],
            valid,
            sensor[i, b],
            fov[i],
            cfg,
            5,
            association == "exact",
        )
        np.testing.assert_allclose(got_x[i, :, b], wx, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(got_P[i, :, b], wP, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(np.asarray(upd.beta0)[i, :, b], w0, rtol=1e-8, atol=1e-10)
        shared += int(np.asarray(upd.gated)[i, :, b].min() > 0 and w0.max() < 1)
    assert shared > 0  # some problems are coupled (both tracks gate measurements)


# ---------------------------------------------------------------------------------------------
# the imagined scans
# ---------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_imagined_scans_have_the_model_statistics():
    """Seeded Monte Carlo over 20,000 scans: detection rate p_d (4 standard errors), noise
    covariance ``noise_scale R`` (5 %), false-alarm count the capped Poisson mean (4 s.e.) and
    their places uniform in the view."""
    B, C = 20000, 5
    lam_rate, fov, p_d, ns = 0.01, 20.0, 0.7, 0.5
    draws = imagined.draw_scans(jax.random.split(jax.random.key(0), B), 1, 1, 1, C, jnp.float32)
    draws = jax.tree.map(lambda a: a[0], draws)
    model = imagined.ScanModel(p_d, ns, lam_rate, C, 0.9, 0.99, 1e-4, True, 1.0, 25.0, "lbp", 5)
    cams = CameraParams(jnp.array([fov]), jnp.array([0.3]), jnp.array([2.0]))
    yx, yy = jnp.full((1, B), 6.0), jnp.full((1, B), -3.0)
    px, py = jnp.zeros((1, B)), jnp.zeros((1, B))
    zx, zy, valid, R = jax.jit(imagined.imagined_scan, static_argnums=(7,))(
        yx, yy, jnp.ones((1, B), bool), px, py, cams, draws, model
    )
    zx, zy, valid = np.asarray(zx)[0], np.asarray(zy)[0], np.asarray(valid)[0]
    rate = valid[0].mean()
    assert abs(rate - p_d) < 4 * math.sqrt(p_d * (1 - p_d) / B)
    e = np.stack([zx[0] - 6.0, zy[0] + 3.0], axis=1)
    want = ns * np.asarray(noise_cov(jnp.zeros(2), jnp.array([6.0, -3.0]), 0.3, 2.0))
    np.testing.assert_allclose(np.cov(e.T), want, rtol=0.05, atol=0.05 * want.max())
    lam = lam_rate * fov * fov
    pmf = [math.exp(-lam) * lam**k / math.factorial(k) for k in range(C)]
    capped = sum(k * p for k, p in enumerate(pmf)) + C * (1 - sum(pmf))
    counts = valid[1:].sum(axis=0)
    assert abs(counts.mean() - capped) < 4 * counts.std() / math.sqrt(B)
    cx = zx[1:][valid[1:]]
    assert (
        np.all(np.abs(cx) <= 10.0)
        and abs(cx.mean()) < 0.3
        and abs(cx.std() - 20 / math.sqrt(12)) < 0.1
    )


# ---------------------------------------------------------------------------------------------
# the Q-value
# ---------------------------------------------------------------------------------------------

_MEAN = np.array([[27, 5, 1, 1], [60, 30, -1, 0], [15, 52, 1.5, 0.5], [0, 0, 0, 0]], np.float64)
_VALID = np.array([True, True, True, False])
_U = np.array(
    [
        [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
        [[0.0, 5.0], [3.0, 0.0], [0.0, -4.0]],
        [[4.0, -1.0], [5.0, 0.0], [2.0, 2.0]],
        [[0.0, 5.0], [3.0, 0.0], [0.0, -4.0]],  # = candidate 1
    ]
)


def _scenario(fidelity, *, samples=6, horizon=3, sim=None, tracker=None, **planner):
    sc = builtin("parking")
    return dataclasses.replace(
        sc,
        planner=dataclasses.replace(
            sc.planner, fidelity=fidelity, samples=samples, horizon=horizon, **planner
        ),
        sim=dataclasses.replace(sc.sim, **(sim or {})),
        tracker=dataclasses.replace(sc.tracker, **(tracker or {})),
    )


def _inputs(sc, dtype):
    cov = np.broadcast_to(np.diag([1.0, 1.0, 0.3, 0.3]), (4, 4, 4))
    belief = Belief(jnp.asarray(_MEAN, dtype), jnp.asarray(cov, dtype), jnp.asarray(_VALID))
    pos = jnp.asarray([a.start for a in sc.agents], dtype)
    return PlanInputs(belief, pos, fleet_params(sc))


@pytest.mark.jitted
@pytest.mark.parametrize("comm_range", [200.0, 22.0])  # complete graph (shared) and a path
def test_perfect_scans_give_the_information_fidelity(comm_range, x64):
    """p_d = 1 (imagined and assumed), no clutter, noise_scale 1e-12, clutter density 1e-12: the
    tracker Q equals the information Q. Derived tolerance: with the targets 30+ m apart (no
    shared gate: d2 >= 30^2 / 40 > gamma) each track takes its own measurement with
    ``beta0 = 1 / (1 + l)``, ``l = p_d N / (lambda (1 - p_d p_g)) >= exp(-gamma/2) / (2 pi
    sqrt(det S)) / (1e-12 * 1e-3)`` with ``det S <= 40^2``: ``beta0 <= 1e-5``; a step's
    covariance then differs by at most ``beta0 tr(K S K^T) <= beta0 tr(P_pred) <= 1e-5 * 100``
    per track, summed over 3 steps x 3 tracks x 3 agents: ``9e-3``, plus float64 rounding."""
    perfect = dict(
        sim=dict(p_d=1.0, noise_scale=1e-12), tracker=dict(p_d=1.0, clutter_density=1e-12)
    )
    cs = dict(comm_range=comm_range)
    sc_i = _scenario("information")
    sc_t = _scenario("tracker", **perfect)
    sc_i = dataclasses.replace(sc_i, consensus=dataclasses.replace(sc_i.consensus, **cs))
    sc_t = dataclasses.replace(sc_t, consensus=dataclasses.replace(sc_t.consensus, **cs))
    inputs = _inputs(sc_i, jnp.float64)
    trajs, keys = draw_samples(jax.random.PRNGKey(5), inputs.belief, sc_t)
    u = jnp.asarray(_U)
    q_i = np.asarray(jax.jit(lambda: q_values_from_samples(trajs, None, inputs, u, sc_i))())
    q_t = np.asarray(jax.jit(lambda: q_values_from_samples(trajs, keys, inputs, u, sc_t))())
    gamma = gate_threshold(sc_t.tracker.p_g)
    l_min = math.exp(-gamma / 2) / (2 * math.pi * 40.0) / (1e-12 * (1 - sc_t.tracker.p_g))
    tol = 27 * 100.0 / (1.0 + l_min) + 1e-9 * np.abs(q_i).max()
    assert np.abs(q_t - q_i).max() <= tol, (q_t, q_i, tol)
    assert np.ptp(q_i) > 100 * tol  # the candidates differ far more than the tolerance


@pytest.mark.jitted
def test_candidates_share_the_scans_and_jit_equals_eager():
    """Common random numbers: identical candidates get identical values, a candidate's value
    does not depend on the rest of the population (nor on its place in it: candidate 2 first in
    a population of other candidates, the same shape, so one compile), other scan keys change
    it (p_d = 0.8, clutter); the compiled call equals the eager one."""
    sc = _scenario(
        "tracker",
        samples=3,
        horizon=2,
        sim=dict(p_d=0.8, clutter_rate=0.004),
        tracker=dict(p_d=0.8, clutter_density=0.004, max_meas=12),
        rollout_clutter_slots=6,
    )
    inputs = _inputs(sc, jnp.float32)
    trajs, keys = draw_samples(jax.random.PRNGKey(6), inputs.belief, sc)
    f = jax.jit(lambda k, u: q_values_from_samples(trajs, k, inputs, u, sc))
    q = np.asarray(f(keys, jnp.asarray(_U, jnp.float32)))
    assert q[1] == q[3]
    rest = np.array([[[1.0, 1.0], [-2.0, 0.0], [0.0, 3.0]], [[-4.0, 0.0], [0.0, 0.0], [1.0, -1.0]]])
    others = np.concatenate([_U[2:3], rest, -rest[:1]])  # candidate 2, then 3 others
    q_others = np.asarray(f(keys, jnp.asarray(others, jnp.float32)))
    np.testing.assert_allclose(q_others[0], q[2], rtol=1e-6)
    assert not np.any(np.isclose(q_others[1:, None], q[None], rtol=1e-4))  # they are others
    other = jax.random.split(jax.random.PRNGKey(7), sc.planner.samples)
    assert not np.allclose(np.asarray(f(other, jnp.asarray(_U, jnp.float32))), q, rtol=1e-4)
    with jax.disable_jit():
        eager = np.asarray(
            q_values_from_samples(trajs, keys, inputs, jnp.asarray(_U, jnp.float32), sc)
        )
    np.testing.assert_allclose(q, eager, rtol=1e-5)
    with pytest.raises(ValueError, match="scan_keys"):
        q_values_from_samples(trajs, None, inputs, jnp.asarray(_U, jnp.float32), sc)
    with pytest.raises(ValueError, match="custom reward"):
        q_values_from_samples(trajs, keys, inputs, jnp.asarray(_U), sc, reward=lambda o, c, m: 0.0)


@pytest.mark.jitted
def test_computed_once_returns_the_mask_unchanged():
    """The fusion guard of the priority gating is the identity on masks, jitted and eager, in
    the shape it guards. Would catch: a guard that rounds (a threshold off 0.5), or that flips
    a true entry."""
    mask = np.asarray(jax.random.bernoulli(jax.random.PRNGKey(0), 0.3, (3, 6, 40)))
    np.testing.assert_array_equal(np.asarray(jax.jit(imagined.computed_once)(mask)), mask)
    with jax.disable_jit():
        np.testing.assert_array_equal(np.asarray(imagined.computed_once(mask)), mask)


@pytest.mark.parametrize("p", [25.0, 1000.0])
def test_pda_spread_in_float32_stays_within_its_rounding_bound(p):
    """A decisive measurement (beta_1 = 1 - 1e-4) at the gate's edge (d^2 = 13.8) re-finds a
    track of position variance ``p`` per axis with ``R = 0.02 I``: the float32 update's ``P+``
    equals the float64 one within the one-pass spread's rounding bound ``8 eps d^2 p / r``
    (relative to ``P+``, whose position block is about ``R``) and stays positive definite.
    Would catch: a cancellation worse than that order (e.g. a spread computed from
    un-normalised weights), or a ``P+`` that loses its sign."""
    r, d2 = 0.02, 13.8
    P = np.diag([p, p, 1.0, 1.0])
    P[0, 2] = P[2, 0] = P[1, 3] = P[3, 1] = 0.5
    R = np.array([[r, 0.0], [0.0, r]])
    s = p + r
    z = np.array([math.sqrt(d2 * s / 2), math.sqrt(d2 * s / 2)])  # innovation on the gate

    def update(dtype):
        a = lambda v: jnp.asarray(np.asarray(v, dtype).reshape((1, 1, 1) + np.shape(v)))  # noqa: E731
        P4 = jnp.asarray(np.asarray(P, dtype)[None, None, None])
        cov, _ = imagined.jpda_update_entries(
            sym4_from_dense(P4),
            tuple(jnp.zeros((1, 1, 1), dtype) for _ in range(4)),
            Sym2(a(R[0, 0]), a(R[0, 1]), a(R[1, 1])),
            a(z[0]),
            a(z[1]),
            a(1e-4),
            jnp.asarray(np.full((1, 1, 1, 1), 1.0 - 1e-4, dtype)),
        )
        return np.asarray(sym4_to_dense(cov), np.float64)[0, 0, 0]

    got = update(np.float32)
    with jax.enable_x64(True):
        want = update(np.float64)
    bound = 8 * np.finfo(np.float32).eps * d2 * p / r
    rel = np.abs(got[:2, :2] - want[:2, :2]).max() / np.abs(want[:2, :2]).max()
    assert rel <= bound, (rel, bound)
    assert np.linalg.eigvalsh(got).min() > 0.0
    assert np.linalg.eigvalsh(want).min() > 0.0
