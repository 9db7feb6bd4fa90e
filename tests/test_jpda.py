"""Tests of jaxmtt.filters.jpda: gating, exact/LBP marginals, the JPDA update.

References: a brute-force enumeration of all joint association events written here, and Stone
Soup (PDAHypothesiser + JPDA / JPDAwithLBP + KalmanUpdater + gm_reduce_single), through the
adapter shared with ``benchmarks/bench_tracker.py`` (``tests/references/stonesoup_jpda.py``).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from references.stonesoup_jpda import PERM, StoneSoupScan
from scipy import stats

from jaxmtt.filters import jpda
from jaxmtt.utils.linalg import NEG_INF

H_POS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])

# --------------------------------------------------------------------------------------------
# Brute-force reference
# --------------------------------------------------------------------------------------------


def brute_force_marginals(log_w: np.ndarray) -> np.ndarray:
    """Enumerate every joint event (recursion over tracks, pruned to possible pairs)."""
    log_w = np.asarray(log_w, dtype=np.float64)
    n_t, m1 = log_w.shape
    possible = log_w > NEG_INF / 2
    w = np.where(
        possible, np.exp(log_w - np.max(np.where(possible, log_w, -np.inf), 1)[:, None]), 0.0
    )
    options = [[j for j in range(m1) if possible[t, j]] for t in range(n_t)]
    beta = np.zeros((n_t, m1))
    total = 0.0
    assign = [0] * n_t

    def rec(t: int, used: int, p: float) -> None:
        nonlocal total
        if t == n_t:
            total += p
            for i, j in enumerate(assign):
                beta[i, j] += p
            return
        for j in options[t]:
            if j == 0:
                assign[t] = 0
                rec(t + 1, used, p * w[t, 0])
            elif not used >> j & 1:
                assign[t] = j
                rec(t + 1, used | 1 << j, p * w[t, j])

    rec(0, 0, 1.0)
    return beta / total


def random_problem(rng, n_t, n_m, *, density=None, p_valid=0.8):
    """Random (log_lik, gated, track_valid) with random gating pattern and invalid slots."""
    track_valid = rng.random(n_t) < p_valid
    meas_valid = rng.random(n_m) < p_valid
    dens = rng.uniform(0.2, 1.0) if density is None else density
    gated = (rng.random((n_t, n_m)) < dens) & track_valid[:, None] & meas_valid[None, :]
    log_lik = rng.normal(-2.0, 2.0, size=(n_t, n_m))
    return log_lik, gated, track_valid


def random_params(rng):
    return dict(
        p_d=float(rng.choice([1.0, rng.uniform(0.5, 0.99)])),
        p_g=float(rng.uniform(0.9, 0.9999)),
        clutter_density=float(10.0 ** rng.uniform(-4, 0)),
    )


def np_log_weights(log_lik, gated, track_valid, p_d, p_g, clutter_density):
    lw = np.where(
        gated & track_valid[:, None], math.log(p_d) + log_lik - math.log(clutter_density), NEG_INF
    )
    miss = np.where(track_valid, math.log(1 - p_d * p_g), 0.0)
    return np.concatenate([miss[:, None], lw], axis=1)


def _batch(rng, n, n_t, n_m, params, **kw):
    probs = [random_problem(rng, n_t, n_m, **kw) for _ in range(n)]
    ll, g, tv = (np.stack(a) for a in zip(*probs, strict=True))
    lw = np.stack([np_log_weights(*p, **params) for p in probs])
    return ll, g, tv, lw


# --------------------------------------------------------------------------------------------
# Gating and weights
# --------------------------------------------------------------------------------------------


def test_gate_threshold_matches_chi2():
    for p in (0.5, 0.9, 0.95, 0.99, 0.999999):
        assert jpda.gate_threshold(p) == pytest.approx(-2 * math.log(1 - p), rel=1e-15)
        for dim in range(1, 8):
            assert jpda.gate_threshold(p, dim) == pytest.approx(stats.chi2.ppf(p, dim), rel=1e-10)


def test_gate_matches_scipy(x64):
    rng = np.random.default_rng(0)
    n_t, n_m = 5, 7
    z_pred = rng.normal(0, 3, (n_t, 2))
    A = rng.normal(size=(n_t, 2, 2))
    S = A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(2)
    z = rng.normal(0, 3, (n_m, 2))
    tv = np.array([1, 1, 0, 1, 1], bool)
    mv = np.array([1, 0, 1, 1, 1, 1, 1], bool)
    z_nan, S_bad = z.copy(), S.copy()
    z_nan[1] = np.nan  # padding may hold anything
    S_bad[2] = 0.0
    thr = jpda.gate_threshold(0.9)
    gated, log_lik = jpda.gate(
        jnp.array(z_pred), jnp.array(S_bad), jnp.array(z_nan), jnp.array(tv), jnp.array(mv), thr
    )
    gated, log_lik = np.asarray(gated), np.asarray(log_lik)
    assert np.all(np.isfinite(log_lik))
    for t in range(n_t):
        for j in range(n_m):
            if tv[t] and mv[j]:
                ref = stats.multivariate_normal(z_pred[t], S[t]).logpdf(z[j])
                d = z[j] - z_pred[t]
                d2 = d @ np.linalg.solve(S[t], d)
                assert log_lik[t, j] == pytest.approx(ref, rel=1e-10, abs=1e-10)
                assert gated[t, j] == (d2 <= thr)
            else:
                assert not gated[t, j]
                assert log_lik[t, j] == NEG_INF
    assert gated.any() and (~gated[np.ix_(tv, mv)]).any()


def test_log_weights_match_numpy(x64):
    rng = np.random.default_rng(1)
    for _ in range(20):
        ll, g, tv = random_problem(rng, 4, 5)
        prm = random_params(rng)
        lw = jpda.association_log_weights(jnp.array(ll), jnp.array(g), jnp.array(tv), **prm)
        np.testing.assert_allclose(lw, np_log_weights(ll, g, tv, **prm), rtol=1e-12)


def test_bad_parameters_raise():
    ll, g, tv = (jnp.zeros((2, 3)), jnp.ones((2, 3), bool), jnp.ones(2, bool))
    ok = dict(p_d=0.9, p_g=0.99, clutter_density=1e-3)
    for name, bad in [
        ("p_d", 0.0),
        ("p_d", 1.01),
        ("p_d", -0.5),
        ("p_g", 0.0),
        ("p_g", 1.0),
        ("p_g", 1.5),
        ("clutter_density", 0.0),
        ("clutter_density", -1.0),
        ("clutter_density", float("inf")),
    ]:
        with pytest.raises(ValueError, match=name):
            jpda.association_log_weights(ll, g, tv, **{**ok, name: bad})
        with pytest.raises(ValueError, match=name):
            jpda.association_probabilities(ll, g, tv, **{**ok, name: bad})
    with pytest.raises(ValueError, match="method"):
        jpda.association_probabilities(ll, g, tv, **ok, method="ehm")
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="iterations"):
            jpda.association_probabilities(ll, g, tv, **ok, method="lbp", lbp_iterations=bad)
        with pytest.raises(ValueError, match="iterations"):
            jpda.marginals_lbp(jnp.zeros((2, 4)), iterations=bad)
    for bad in (0.0, 1.0, -0.1, 2.0):
        with pytest.raises(ValueError, match="p_g"):
            jpda.gate_threshold(bad)
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="dim"):
            jpda.gate_threshold(0.9, bad)
    n = jpda.EXACT_HARD_LIMIT + 1
    with pytest.raises(ValueError, match="exact"):
        jpda.marginals_exact(jnp.zeros((n, n + 1)))
    with pytest.raises(ValueError, match="exact"):
        jpda.association_probabilities(
            jnp.zeros((n, n)), jnp.ones((n, n), bool), jnp.ones(n, bool), **ok
        )


# --------------------------------------------------------------------------------------------
# Exact marginals vs brute force
# --------------------------------------------------------------------------------------------


def test_exact_equals_brute_force(x64):
    """100 random gated problems, 6 x 6 (vmapped, eager); the jitted sweep covers more shapes."""
    shape = (6, 6)
    rng = np.random.default_rng(10)
    n = 100
    prm = random_params(rng)
    ll, g, tv, lw = _batch(rng, n, *shape, prm)
    beta = jax.vmap(lambda a, b, c: jpda.association_probabilities(a, b, c, **prm))(
        jnp.array(ll), jnp.array(g), jnp.array(tv)
    )
    beta = np.asarray(beta)
    for i in range(n):
        np.testing.assert_allclose(beta[i], brute_force_marginals(lw[i]), atol=1e-6)
    np.testing.assert_allclose(beta.sum(-1), 1.0, atol=1e-9)
    # invalid track slots: missed with certainty
    np.testing.assert_allclose(beta[~tv][:, 0], 1.0, atol=1e-12)


def _sparse_large_problem(rng, n_t, n_m, per_track=2):
    """Sparse gating (each track sees `per_track` nearby measurements) so brute force is cheap."""
    tv = np.ones(n_t, bool)
    tv[rng.integers(n_t)] = False
    g = np.zeros((n_t, n_m), bool)
    for t in range(n_t):
        c = rng.integers(n_m)
        g[t, [(c + k) % n_m for k in range(per_track)]] = True
    g &= tv[:, None]
    ll = rng.normal(-1.0, 1.5, size=(n_t, n_m))
    return ll, g, tv


@pytest.mark.jitted
def test_exact_equals_brute_force_sweep(x64):
    """Jitted sweep: 800 random problems up to 6 x 6 with random parameters and gating."""
    rng = np.random.default_rng(11)
    f = jax.jit(jax.vmap(jpda.marginals_exact))
    for shape in [(6, 6), (6, 3), (3, 6), (5, 1), (1, 5)]:
        n = 200 if shape == (6, 6) else 150
        lw = np.stack(
            [np_log_weights(*random_problem(rng, *shape), **random_params(rng)) for _ in range(n)]
        )
        beta = np.asarray(f(jnp.array(lw)))
        ref = np.stack([brute_force_marginals(a) for a in lw])
        np.testing.assert_allclose(beta, ref, atol=1e-6)
        np.testing.assert_allclose(beta.sum(-1), 1.0, atol=1e-9)


@pytest.mark.jitted
def test_exact_at_largest_size(x64):
    """min(T, M) = MAX_EXACT_MEASUREMENTS (both orientations), and 3 tracks x 30 measurements."""
    rng = np.random.default_rng(12)
    prm = dict(p_d=0.9, p_g=0.99, clutter_density=1e-2)
    k = jpda.MAX_EXACT_MEASUREMENTS
    f = jax.jit(jax.vmap(jpda.marginals_exact))
    for shape in [(k, k), (k, k + 3)]:  # subsets of measurements / of tracks
        lw = np.stack(
            [np_log_weights(*_sparse_large_problem(rng, *shape), **prm) for _ in range(3)]
        )
        beta = np.asarray(f(jnp.array(lw)))
        for b, a in zip(beta, lw, strict=True):
            np.testing.assert_allclose(b, brute_force_marginals(a), atol=1e-6)
    ll, g, tv = random_problem(rng, 3, 30, density=0.5, p_valid=1.0)
    lw = np_log_weights(ll, g, tv, p_d=0.95, p_g=0.99, clutter_density=1e-3)
    beta = np.asarray(jax.jit(jpda.marginals_exact)(jnp.array(lw)))
    np.testing.assert_allclose(beta, brute_force_marginals(lw), atol=1e-6)


# --------------------------------------------------------------------------------------------
# LBP vs Stone Soup
# --------------------------------------------------------------------------------------------


def test_lbp_equals_stonesoup_fixed_iterations(x64):
    """Same message schedule: Stone Soup's LBP with delta=inf runs exactly n_iterations sweeps."""
    from stonesoup.dataassociator.probability import JPDAwithLBP

    rng = np.random.default_rng(5)
    lw = np.stack(
        [
            np_log_weights(*random_problem(rng, 5, 6, p_valid=1.0), **random_params(rng))
            for _ in range(40)
        ]
    )
    for k in (1, 2, 5, 20):
        ours = np.asarray(
            jax.vmap(lambda a, k=k: jpda.marginals_lbp(a, iterations=k))(jnp.array(lw))
        )
        for a, b in zip(lw, ours, strict=True):
            lik = np.exp(a)  # Stone Soup's likelihood matrix (zeros where gated out)
            ref = JPDAwithLBP._loopy_belief_propagation(lik / lik[:, :1], k, np.inf)
            np.testing.assert_allclose(b, ref, atol=1e-10)


# --- Stone Soup scenes --------------------------------------------------------------------------


def _scene(rng, n_t, n_m, *, r_std=0.5, spread=1.5):
    """Crossing-ish tracks near the origin, detections near them: ``(mean, cov, z, R)``."""
    R = np.diag([r_std**2, (0.8 * r_std) ** 2])
    R[0, 1] = R[1, 0] = 0.3 * r_std**2 * 0.8
    mean, cov = np.zeros((n_t, 4)), np.zeros((n_t, 4, 4))
    for i in range(n_t):
        ang = np.pi * i / n_t + rng.normal(0, 0.2)
        pos = -np.array([np.cos(ang), np.sin(ang)]) * rng.uniform(0.5, 1.0)
        vel = -pos + rng.normal(0, 0.2, 2)
        var = rng.uniform([0.2, 0.05, 0.2, 0.05], [0.6, 0.2, 0.6, 0.2])  # (x, vx, y, vy)
        mean[i] = [pos[0], pos[1], vel[0], vel[1]]
        cov[i] = np.diag(var[PERM])
    z = np.array([rng.normal(0.0, spread * r_std, 2) for _ in range(n_m)]).reshape(n_m, 2)
    return mean, cov, z, R


def _padded_beta(beta, n_t, n_m):
    """``beta`` of a smaller problem in a ``[n_t, n_m + 1]`` table (padding rows: certain miss)."""
    out = np.zeros((n_t, n_m + 1))
    out[:, 0] = 1.0
    out[: beta.shape[0], : beta.shape[1]] = beta
    return out


#: (tracks, detections, seed) of the shared Stone Soup problems, padded to 3 x 4 on our side.
_SCENES = [(2, 2, 0), (2, 3, 1), (3, 3, 2), (3, 4, 3), (2, 4, 4), (3, 2, 5)]
_T_PAD, _M_PAD = 3, 4


def test_jpda_probabilities_and_update_equal_stonesoup(x64):
    """Stone Soup's JPDA / JPDAwithLBP and JPDA posteriors vs ours, on padded shared problems."""
    p_d, p_g, lam = 0.9, 0.99, 0.05
    b = len(_SCENES)
    means, covs = np.zeros((b, _T_PAD, 4)), np.tile(np.eye(4), (b, _T_PAD, 1, 1))
    z = np.full((b, _M_PAD, 2), np.nan)  # padding rows hold NaN on purpose
    tv, mv = np.zeros((b, _T_PAD), bool), np.zeros((b, _M_PAD), bool)
    R = None
    ref_exact, ref_lbp, ref_mu, ref_cov = [], [], [], []
    for i, (n_t, n_m, seed) in enumerate(_SCENES):
        rng = np.random.default_rng(100 + seed)
        prior_mean, prior_cov, zz, R = _scene(rng, n_t, n_m)
        kw = dict(dt=1.0, q=0.1, p_d=p_d, p_g=p_g, clutter_density=lam)
        exact = StoneSoupScan(prior_mean, prior_cov, zz, R, **kw)
        beta, mu, cov = exact.arrays()
        ref_exact.append(_padded_beta(beta, _T_PAD, _M_PAD))
        lbp = StoneSoupScan(prior_mean, prior_cov, zz, R, lbp=True, **kw).arrays()[0]
        ref_lbp.append(_padded_beta(lbp, _T_PAD, _M_PAD))
        ref_mu.append(np.concatenate([mu, np.zeros((_T_PAD - n_t, 4))]))
        ref_cov.append(np.concatenate([cov, np.tile(np.eye(4), (_T_PAD - n_t, 1, 1))]))
        means[i, :n_t], covs[i, :n_t] = exact.predicted()
        z[i, :n_m] = zz
        tv[i, :n_t], mv[i, :n_m] = True, True
        assert (ref_exact[-1][:, 1:] > 0.05).sum() >= n_t  # genuinely ambiguous associations

    H = jnp.array(H_POS)
    Rj = jnp.array(R)

    def ours(mean, cov, zz, t_ok, m_ok):
        S = H @ cov @ H.T + Rj
        gated, log_lik = jpda.gate(mean @ H.T, S, zz, t_ok, m_ok, jpda.gate_threshold(p_g))
        kw = dict(p_d=p_d, p_g=p_g, clutter_density=lam)
        beta = jpda.association_probabilities(log_lik, gated, t_ok, **kw)
        # LBP: Stone Soup stops at its convergence test (delta = 1e-3); we run to the fixed point
        beta_lbp = jpda.association_probabilities(
            log_lik, gated, t_ok, **kw, method="lbp", lbp_iterations=50
        )
        upd = jax.vmap(jpda.jpda_update, in_axes=(0, 0, None, 0, None, None))
        return (beta, beta_lbp, *upd(mean, cov, zz, beta, Rj, H))

    beta, beta_lbp, mu, cov = (
        np.asarray(a) for a in jax.vmap(ours)(*(jnp.array(a) for a in (means, covs, z, tv, mv)))
    )
    np.testing.assert_allclose(beta, np.stack(ref_exact), atol=1e-9)
    np.testing.assert_allclose(beta_lbp, np.stack(ref_lbp), atol=1e-3)
    assert np.abs(beta_lbp - np.stack(ref_lbp)).max() > 0  # Stone Soup stopped before the end
    np.testing.assert_allclose(mu[tv], np.stack(ref_mu)[tv], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(cov[tv], np.stack(ref_cov)[tv], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(mu[~tv], means[~tv])  # padded track slots: certain miss


# --------------------------------------------------------------------------------------------
# JPDA update
# --------------------------------------------------------------------------------------------


def test_update_ignores_padding_and_reduces_to_kalman(x64):
    rng = np.random.default_rng(6)
    x = rng.normal(size=4)
    A = rng.normal(size=(4, 4))
    P = A @ A.T + np.eye(4)
    R = np.array([[0.3, 0.05], [0.05, 0.2]])
    z = rng.normal(size=(4, 2))
    beta = np.array([0.2, 0.5, 0.3, 0.0, 0.0])
    mu, cov = jpda.jpda_update(
        jnp.array(x),
        jnp.array(P),
        jnp.array(z[:2]),
        jnp.array(beta[:3]),
        jnp.array(R),
        jnp.array(H_POS),
    )
    z_pad = z.copy()
    z_pad[2:] = np.nan
    mu2, cov2 = jpda.jpda_update(
        jnp.array(x),
        jnp.array(P),
        jnp.array(z_pad),
        jnp.array(beta),
        jnp.array(R),
        jnp.array(H_POS),
    )
    np.testing.assert_allclose(mu2, mu, rtol=1e-12)
    np.testing.assert_allclose(cov2, cov, rtol=1e-12)
    # certain association: the ordinary Kalman update; certain miss: the prediction
    S = H_POS @ P @ H_POS.T + R
    K = P @ H_POS.T @ np.linalg.inv(S)
    mu3, cov3 = jpda.jpda_update(
        jnp.array(x),
        jnp.array(P),
        jnp.array(z_pad),
        jnp.array([0.0, 0, 1, 0, 0]),
        jnp.array(R),
        jnp.array(H_POS),
    )
    np.testing.assert_allclose(mu3, x + K @ (z[1] - H_POS @ x), rtol=1e-10)
    np.testing.assert_allclose(cov3, (np.eye(4) - K @ H_POS) @ P, rtol=1e-9, atol=1e-12)
    mu4, cov4 = jpda.jpda_update(
        jnp.array(x),
        jnp.array(P),
        jnp.array(z_pad),
        jnp.array([1.0, 0, 0, 0, 0]),
        jnp.array(R),
        jnp.array(H_POS),
    )
    np.testing.assert_allclose(mu4, x)
    np.testing.assert_allclose(cov4, P, rtol=1e-12)


# --------------------------------------------------------------------------------------------
# Why exact is the default: LBP on a tightly coupled crossing
# --------------------------------------------------------------------------------------------


def test_lbp_error_on_2x2_crossing(x64):
    """Two tracks at x = -/+0.5, two detections at x = -/+0.55 (S = I): all four pairs likely.

    With the correct pairing sqrt(3) times as likely per pair as the crossed one and large
    likelihood ratios (tiny clutter), exact JPDA gives about 0.75 / 0.25; LBP converges to
    a nearly hard 1 / 0 assignment: an error near 0.25 in the marginals.
    """
    z_pred = jnp.array([[-0.5, 0.0], [0.5, 0.0]])
    S = jnp.stack([jnp.eye(2)] * 2)
    u = 0.5 * math.log(3.0)  # log(a / b) = u / sigma^2 = log(sqrt(3))
    z = jnp.array([[-u, 0.0], [u, 0.0]])
    ones = jnp.ones(2, bool)
    gated, log_lik = jpda.gate(z_pred, S, z, ones, ones, jpda.gate_threshold(0.99))
    assert np.all(gated)
    prm = dict(p_d=0.9, p_g=0.99, clutter_density=1e-6)
    ex = np.asarray(jpda.association_probabilities(log_lik, gated, ones, **prm))
    lw = np.asarray(jpda.association_log_weights(log_lik, gated, ones, **prm))
    np.testing.assert_allclose(ex, brute_force_marginals(lw), atol=1e-9)
    np.testing.assert_allclose(ex[:, 1:], [[0.75, 0.25], [0.25, 0.75]], atol=0.01)
    lbp = np.asarray(jpda.association_probabilities(log_lik, gated, ones, **prm, method="lbp"))
    err = np.abs(lbp - ex).max()
    assert 0.2 < err < 0.26


# --------------------------------------------------------------------------------------------
# Compiled, batched entry point equals the eager one
# --------------------------------------------------------------------------------------------


_KERNEL_PRM = dict(p_d=0.95, p_g=0.99, clutter_density=1e-4)  # large likelihood ratios


def _tracker_kernel(z_pred, S, z, tv, mv, mean, cov, R, *, method):
    gated, log_lik = jpda.gate(z_pred, S, z, tv, mv, jpda.gate_threshold(0.99))
    beta = jpda.association_probabilities(log_lik, gated, tv, **_KERNEL_PRM, method=method)
    H = jnp.asarray(H_POS, mean.dtype)
    upd = jax.vmap(jpda.jpda_update, in_axes=(0, 0, None, 0, 0, None))
    return (beta, *upd(mean, cov, z, beta, R, H))


def _kernel_inputs(rng, batch, n_t, n_m):
    """float32 problems: tracks near each other, covariance scales over five decades."""
    mean = rng.normal(0, 1.5, (batch, n_t, 4))
    A = rng.normal(size=(batch, n_t, 4, 4)) * 0.3
    scale = 10.0 ** rng.uniform(-2, 3, (batch, n_t, 1, 1))
    cov = (A @ np.swapaxes(A, -1, -2) + 0.2 * np.eye(4)) * scale
    R = np.broadcast_to(np.diag([0.1, 0.15]), (batch, n_t, 2, 2)).copy()
    z_pred = mean[..., :2]
    S = H_POS @ cov @ H_POS.T + R
    tv = rng.random((batch, n_t)) < 0.8
    mv = rng.random((batch, n_m)) < 0.8
    z = z_pred[:, rng.integers(n_t, size=n_m)] + rng.normal(0, 0.5, (batch, n_m, 2))
    z = np.where(mv[..., None], z, np.nan)  # padding rows hold NaN on purpose
    return tuple(
        np.asarray(a, np.float32) if a.dtype.kind == "f" else a
        for a in (z_pred, S, z, tv, mv, mean, cov, R)
    )


@pytest.mark.jitted
def test_jit_vmap_equals_eager_float32():
    """jit(vmap) of gate + association_probabilities + jpda_update equals the eager result.

    Also the float32 guarantees: finite, rows summing to one, exact marginals equal to brute
    force, updated covariances symmetric positive definite.
    """
    rng = np.random.default_rng(8)
    args = tuple(jnp.array(a) for a in _kernel_inputs(rng, 16, 4, 6))
    z_pred, S, z, tv, mv = args[:5]
    gated, log_lik = jax.jit(jax.vmap(lambda *a: jpda.gate(*a, jpda.gate_threshold(0.99))))(
        z_pred, S, z, tv, mv
    )
    log_w = jax.jit(jax.vmap(lambda a, b, c: jpda.association_log_weights(a, b, c, **_KERNEL_PRM)))(
        log_lik, gated, tv
    )
    ref = np.stack([brute_force_marginals(a) for a in np.asarray(log_w, np.float64)])
    for method in ("exact", "lbp"):

        def fn(*a, method=method):
            return _tracker_kernel(*a, method=method)

        compiled = jax.jit(jax.vmap(fn))(*args)
        with jax.disable_jit():
            eager = jax.vmap(fn)(*args)
        for c, e in zip(compiled, eager, strict=True):
            assert c.dtype == jnp.float32
            assert np.all(np.isfinite(c))
            np.testing.assert_allclose(c, e, rtol=2e-4, atol=2e-5)
        beta, _, cov = (np.asarray(a) for a in compiled)
        np.testing.assert_allclose(beta.sum(-1), 1.0, atol=1e-5)
        assert np.all(beta >= 0) and (beta[..., 1:] > 0.05).any()
        if method == "exact":
            np.testing.assert_allclose(beta, ref, atol=2e-4)
        np.testing.assert_array_equal(cov, np.swapaxes(cov, -1, -2))
        assert np.linalg.eigvalsh(cov.astype(np.float64)).min() > 0


# --------------------------------------------------------------------------------------------
# Study: LBP error against exact on random scenes (numbers reported in docs/jpda.md)
# --------------------------------------------------------------------------------------------

#: (name, clutter density per unit area, side of the square region) of the study's problem sets.
STUDY_SETS = [("cluttered", 0.05, 10.0), ("sparse clutter", 1e-4, 6.0)]


def _study_problems(rng, n, lam, side, n_t_max=6, n_m_max=12, p_d=0.9, sigma=0.5):
    """Random scenes: 1-6 targets uniform in a square, S = sigma^2 I, P_D detections + clutter."""
    z_pred = np.zeros((n, n_t_max, 2))
    z = np.zeros((n, n_m_max, 2))
    tv = np.zeros((n, n_t_max), bool)
    mv = np.zeros((n, n_m_max), bool)
    for i in range(n):
        nt = rng.integers(1, n_t_max + 1)
        pos = rng.uniform(0, side, (nt, 2))
        det = pos[rng.random(nt) < p_d]
        det = det + rng.normal(0, sigma, det.shape)
        clutter = rng.uniform(0, side, (rng.poisson(lam * side**2), 2))
        zz = np.concatenate([det, clutter])[:n_m_max]
        z_pred[i, :nt], tv[i, :nt] = pos, True
        z[i, : len(zz)], mv[i, : len(zz)] = zz, True
    S = np.broadcast_to(sigma**2 * np.eye(2), (n, n_t_max, 2, 2))
    return z_pred, S, z, tv, mv


def lbp_error_study(n=1000, seed=123, iterations=(20, 200)):
    """Mean and worst absolute marginal error of LBP against exact, per problem set.

    Errors are taken over valid track rows and the valid columns (missed + real measurements);
    "worst" is the largest single-entry error over all problems. Returns a dict
    ``{(set name, iterations): (mean error, worst error, fraction of problems with error > 0.05)}``.
    """
    p_d, p_g = 0.9, 0.99
    out = {}
    for name, lam, side in STUDY_SETS:
        rng = np.random.default_rng(seed)
        z_pred, S, z, tv, mv = _study_problems(rng, n, lam, side, p_d=p_d)

        def probs(zp, s, zz, t, m, method, it, lam=lam):
            gated, log_lik = jpda.gate(zp, s, zz, t, m, jpda.gate_threshold(p_g))
            return jpda.association_probabilities(
                log_lik,
                gated,
                t,
                p_d=p_d,
                p_g=p_g,
                clutter_density=lam,
                method=method,
                lbp_iterations=it,
            )

        args = tuple(jnp.array(a) for a in (z_pred, S, z, tv, mv))
        exact = np.asarray(jax.jit(jax.vmap(lambda *a: probs(*a, "exact", 0)))(*args))
        mask = tv[:, :, None] & np.concatenate([np.ones((n, 1), bool), mv], 1)[:, None, :]
        for it in iterations:
            lbp = np.asarray(jax.jit(jax.vmap(lambda *a, it=it: probs(*a, "lbp", it)))(*args))
            err = np.where(mask, np.abs(lbp - exact), 0.0)
            per_problem = err.reshape(n, -1).max(1)
            out[(name, it)] = (
                float(err.sum() / mask.sum()),
                float(err.max()),
                float((per_problem > 0.05).mean()),
            )
    return out


#: The numbers reported in docs/jpda.md: (mean error, worst error, fraction of problems > 0.05).
STUDY_RESULTS = {
    ("cluttered", 20): (1.78e-3, 0.270, 0.111),
    ("cluttered", 200): (1.78e-3, 0.270, 0.112),
    ("sparse clutter", 20): (1.30e-2, 0.389, 0.225),
    ("sparse clutter", 200): (1.47e-2, 0.465, 0.227),
}


@pytest.mark.jitted
def test_lbp_error_study(x64):
    """Reproduces the LBP-vs-exact error study of docs/jpda.md (1000 seeded problems per set)."""
    res = lbp_error_study(n=1000)
    assert res.keys() == STUDY_RESULTS.keys()
    for key, val in res.items():
        np.testing.assert_allclose(val, STUDY_RESULTS[key], rtol=0.02, atol=5e-5)


if __name__ == "__main__":  # regenerate the numbers of docs/jpda.md
    with jax.enable_x64(True):
        for key, val in lbp_error_study().items():
            print(key, "mean {:.2e}  worst {:.3f}  frac>0.05 {:.4f}".format(*val))


@pytest.mark.jitted
def test_lbp_on_active_rows_equals_every_row():
    """``max_rows``: the sweeps of the rows with a gated measurement only give the same beliefs
    (to float32 rounding: XLA may order a reduction differently in another shape), also with
    more active rows than ``max_rows`` (all rows then) and under vmap over agents; the idle
    rows' beliefs are exactly ``(1, 0, ..., 0)``. Compiled, as the tracker runs it (eagerly,
    the 20 sweeps of 96-row tables cost ~10 s of per-primitive compilation)."""
    rng = np.random.default_rng(1)
    t_cap, m = 96, 16
    lws = []
    for a in range(6):
        lw = np.full((t_cap, m + 1), NEG_INF, np.float32)
        lw[:, 0] = -2.3
        rows = rng.choice(t_cap, 20 if a == 0 else 2 + 3 * (a % 4), replace=False)
        for r in rows:
            cols = rng.choice(m, rng.integers(1, 8), replace=False)
            lw[r, 1 + cols] = rng.normal(3.0, 4.0, len(cols))
        lws.append(lw)
    lws = np.stack(lws)
    every = jax.jit(jax.vmap(lambda x: jpda.marginals_lbp(x, iterations=20)))(lws)
    active = jax.jit(jax.vmap(lambda x: jpda.marginals_lbp(x, iterations=20, max_rows=16)))(lws)
    np.testing.assert_allclose(np.asarray(active), np.asarray(every), rtol=1e-5, atol=1e-6)
    alone = jax.jit(lambda x: jpda.marginals_lbp(x, iterations=20, max_rows=16))(lws[1])
    np.testing.assert_allclose(np.asarray(alone), np.asarray(every[1]), rtol=1e-5, atol=1e-6)
    idle = np.all(lws[:, :, 1:] <= NEG_INF, axis=-1)
    np.testing.assert_array_equal(
        np.asarray(active)[idle], np.eye(m + 1)[0][None].repeat(idle.sum(), 0)
    )
