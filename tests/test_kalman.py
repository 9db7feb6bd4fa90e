import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxmtt.filters import kalman
from jaxmtt.models.motion import H_POS, ncv_matrices
from jaxmtt.sensors.camera import noise_cov


def _rand_spd(rng, n, scale=1.0):
    A = rng.normal(size=(n, n))
    return scale * (A @ A.T + n * np.eye(n))


def _np_predict(x, P, F, Q):
    return F @ x, F @ P @ F.T + Q


def _np_update(x, P, z, R, H):
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    return x + K @ (z - H @ x), (np.eye(len(x)) - K @ H) @ P


def test_predict_update_match_numpy(x64):
    rng = np.random.default_rng(0)
    F, Q = ncv_matrices(0.2, 1.0)
    H = H_POS
    for _ in range(50):
        x, P = rng.normal(size=4), _rand_spd(rng, 4)
        z, R = rng.normal(size=2), _rand_spd(rng, 2, 0.3)
        xp, Pp = kalman.predict(jnp.array(x), jnp.array(P), jnp.array(F), jnp.array(Q))
        xr, Pr = _np_predict(x, P, F, Q)
        np.testing.assert_allclose(xp, xr, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(Pp, Pr, rtol=1e-6, atol=1e-9)
        xu, Pu = kalman.update(jnp.array(x), jnp.array(P), jnp.array(z), jnp.array(R), jnp.array(H))
        xr, Pr = _np_update(x, P, z, R, H)
        np.testing.assert_allclose(xu, xr, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(Pu, Pr, rtol=1e-6, atol=1e-9)


def test_information_form_roundtrip_and_update_equal_covariance_form(x64):
    rng = np.random.default_rng(1)
    H = jnp.array(H_POS)
    for _ in range(30):
        x, P = jnp.array(rng.normal(size=4)), jnp.array(_rand_spd(rng, 4))
        z, R = jnp.array(rng.normal(size=2)), jnp.array(_rand_spd(rng, 2, 0.5))
        om, q = kalman.to_information(x, P)
        x2, P2 = kalman.from_information(om, q)
        np.testing.assert_allclose(x2, x, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(P2, P, rtol=1e-8, atol=1e-10)
        om_u, q_u = kalman.information_update(om, q, z, R, H)
        xu, Pu = kalman.update(x, P, z, R, H)
        xi, Pi = kalman.from_information(om_u, q_u)
        np.testing.assert_allclose(xi, xu, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(Pi, Pu, rtol=1e-7, atol=1e-9)
        # information prediction (reference form) equals covariance prediction
        F, Q = (jnp.array(a) for a in ncv_matrices(1.0, 0.7))
        om_p, q_p = kalman.information_predict(om, q, F, Q)
        xp, Pp = kalman.predict(x, P, F, Q)
        np.testing.assert_allclose(jnp.linalg.inv(om_p), Pp, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(jnp.linalg.solve(om_p, q_p), xp, rtol=1e-7, atol=1e-9)


@pytest.mark.jitted
def test_covariance_stays_pd_over_1000_random_steps_float32():
    F, Q = (jnp.asarray(a, jnp.float32) for a in ncv_matrices(0.2, 1.0))
    H = jnp.asarray(H_POS, jnp.float32)

    def step(carry, key):
        x, P = carry
        k1, k2, k3 = jax.random.split(key, 3)
        x, P = kalman.predict(x, P, F, Q)
        # wildly varying measurement quality: from 1 mm to 100 m standard deviation
        scale = 10.0 ** jax.random.uniform(k1, (), minval=-6.0, maxval=4.0)
        A = jax.random.normal(k2, (2, 2))
        R = scale * (A @ A.T + 0.1 * jnp.eye(2))
        z = H @ x + jax.random.normal(k3, (2,))
        x, P = kalman.update(x, P, z, R, H)
        return (x, P), jnp.linalg.eigvalsh(P)

    x0 = jnp.zeros(4, jnp.float32)
    P0 = jnp.diag(jnp.array([100.0, 100.0, 9.0, 9.0], jnp.float32))
    _, eig = jax.jit(lambda k: jax.lax.scan(step, (x0, P0), jax.random.split(k, 1000)))(
        jax.random.PRNGKey(3)
    )
    eig = np.asarray(eig)
    assert eig.dtype == np.float32
    assert np.all(np.isfinite(eig))
    assert np.all(eig > 0), eig.min()


@pytest.mark.jitted
def test_nees_single_target_single_camera_within_chi2_band():
    """A target seen by one camera for 200 scans: mean NEES inside the 95% chi-square band."""
    dt, sigma_a = 0.2, 1.0
    F, Q = (jnp.asarray(a, jnp.float32) for a in ncv_matrices(dt, sigma_a))
    H = jnp.asarray(H_POS, jnp.float32)
    L = jnp.linalg.cholesky(Q + 1e-12 * jnp.eye(4))
    sensor = jnp.array([0.0, 0.0])
    n_steps, n_runs = 200, 50

    def run(key):
        k0, kr = jax.random.split(key)
        x_true = jnp.array([2.0, -1.0, 1.0, 0.5]) + jax.random.normal(k0, (4,)) * jnp.array(
            [1.0, 1.0, 0.5, 0.5]
        )
        x0 = jnp.array([2.0, -1.0, 1.0, 0.5])
        P0 = jnp.diag(jnp.array([1.0, 1.0, 0.25, 0.25]))

        def step(carry, key):
            xt, x, P = carry
            kw, kv = jax.random.split(key)
            xt = F @ xt + L @ jax.random.normal(kw, (4,))
            R = noise_cov(sensor, xt[:2], 0.1, 2.0)
            z = xt[:2] + jnp.linalg.cholesky(R) @ jax.random.normal(kv, (2,))
            x, P = kalman.predict(x, P, F, Q)
            x, P = kalman.update(x, P, z, R, H)
            e = xt - x
            return (xt, x, P), e @ jnp.linalg.solve(P, e)

        _, nees = jax.lax.scan(step, (x_true, x0, P0), jax.random.split(kr, n_steps))
        return nees

    nees = jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(7), n_runs))
    nees = np.asarray(nees)
    # Average NEES over runs at each time; its time average must be in the 95% band of
    # chi2(4 * n_runs) / n_runs, and >= 90% of the per-time averages inside it too.
    per_time = nees.mean(axis=0)
    lo, hi = stats.chi2.ppf([0.025, 0.975], 4 * n_runs) / n_runs
    assert lo < per_time.mean() < hi, per_time.mean()
    assert np.mean((per_time > lo) & (per_time < hi)) >= 0.9
