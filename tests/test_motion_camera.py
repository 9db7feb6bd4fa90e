from datetime import timedelta

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.models.motion import agent_init, agent_step, clip_speed, ncv_matrices
from jaxmtt.sensors.camera import CameraParams, in_fov, measure, noise_cov


def test_ncv_matches_stonesoup(x64):
    from stonesoup.models.transition.linear import (
        CombinedLinearGaussianTransitionModel,
        ConstantVelocity,
    )

    dt, sigma = 0.2, 1.3
    F, Q = ncv_matrices(dt, sigma)
    model = CombinedLinearGaussianTransitionModel([ConstantVelocity(sigma**2)] * 2)
    # Stone Soup orders (x, vx, y, vy); ours is (x, y, vx, vy).
    perm = [0, 2, 1, 3]
    Fs = model.matrix(time_interval=timedelta(seconds=dt))
    Qs = model.covar(time_interval=timedelta(seconds=dt))
    np.testing.assert_allclose(F, np.asarray(Fs)[np.ix_(perm, perm)], atol=1e-12)
    np.testing.assert_allclose(Q, np.asarray(Qs)[np.ix_(perm, perm)], atol=1e-12)


@pytest.mark.parametrize("dt,sigma", [(0.0, 1.0), (-1.0, 1.0), (0.2, -0.5), (0.2, float("nan"))])
def test_ncv_rejects_bad_parameters(dt, sigma):
    with pytest.raises(ValueError, match="dt|sigma_a"):
        ncv_matrices(dt, sigma)


def test_agent_step_clips_and_heading():
    s = agent_init(jnp.array([1.0, 2.0]), theta=0.3)
    s1 = agent_step(s, jnp.array([30.0, 40.0]), 5.0, 1.0)
    np.testing.assert_allclose(s1.vel, [3.0, 4.0], rtol=1e-6)
    np.testing.assert_allclose(s1.pos, [4.0, 6.0], rtol=1e-6)
    np.testing.assert_allclose(s1.theta, np.arctan2(4.0, 3.0), rtol=1e-6)
    s2 = agent_step(s1, jnp.zeros(2), 5.0, 1.0)  # hover keeps heading
    np.testing.assert_allclose(s2.theta, s1.theta)
    np.testing.assert_allclose(s2.pos, s1.pos)
    slow = clip_speed(jnp.array([1.0, -1.0]), 5.0)
    np.testing.assert_allclose(slow, [1.0, -1.0])


def test_in_fov_square():
    p = jnp.array([10.0, 10.0])
    pts = jnp.array(
        [[10.0, 10.0], [19.9, 10.0], [20.1, 10.0], [19.0, 19.0], [0.0, 0.0], [-1.0, 1.0]]
    )
    np.testing.assert_array_equal(in_fov(p, pts, 20.0), [True, True, False, True, True, False])


def test_noise_cov_matches_rotation_formula(x64):
    rng = np.random.default_rng(0)
    for _ in range(50):
        s, x = rng.uniform(-30, 30, 2), rng.uniform(-30, 30, 2)
        alpha, r0 = rng.uniform(0.05, 0.5), 2.0
        d = x - s
        r = max(np.hypot(*d), r0)
        rho = np.arctan2(d[1], d[0])
        G = np.array([[np.cos(rho), -np.sin(rho)], [np.sin(rho), np.cos(rho)]])
        ref = alpha * G @ np.diag([0.1 * r, 0.1 * np.pi * r]) @ G.T
        np.testing.assert_allclose(
            noise_cov(jnp.array(s), jnp.array(x), alpha, r0), ref, rtol=1e-10
        )
    # minimal range and zero distance
    R0 = noise_cov(jnp.zeros(2), jnp.zeros(2), 0.1, 2.0)
    np.testing.assert_allclose(R0, 0.1 * np.diag([0.2, 0.2 * np.pi]), rtol=1e-10)


@pytest.mark.jitted
def test_measure_statistics_and_mask():
    cam = CameraParams(fov=jnp.float32(20.0), alpha=jnp.float32(0.2), r0=jnp.float32(2.0))
    sensor = jnp.array([0.0, 0.0])
    targets = jnp.array([[5.0, 3.0], [-4.0, 6.0], [30.0, 0.0], [2.0, 2.0]])
    observable = jnp.array([True, True, True, False])  # target 3 occluded, target 2 outside
    n = 4000
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    f = jax.jit(
        jax.vmap(lambda k: measure(k, sensor, targets, observable, cam, p_d=0.9, max_meas=6))
    )
    scans, from_t, src = f(keys)
    # never target 2 (outside FoV) or 3 (occluded); no clutter
    assert not np.any(np.isin(np.asarray(src), [2, 3]))
    np.testing.assert_array_equal(np.asarray(from_t), np.asarray(scans.valid))
    for t in (0, 1):
        hit = np.asarray(src) == t
        rate = hit.sum() / n
        assert abs(rate - 0.9) < 4 * np.sqrt(0.09 / n)
        z = np.asarray(scans.z)[hit]
        err = z - np.asarray(targets[t])
        R = np.asarray(noise_cov(sensor, targets[t], cam.alpha, cam.r0))
        cov = np.cov(err.T)
        np.testing.assert_allclose(cov, R, atol=0.1 * np.abs(R).max())
        assert np.all(np.abs(err.mean(0)) < 5 * np.sqrt(np.diag(R) / hit.sum()))


@pytest.mark.jitted
def test_measure_clutter_in_fov_and_poisson():
    cam = CameraParams(fov=jnp.float32(10.0), alpha=jnp.float32(0.1), r0=jnp.float32(2.0))
    sensor = jnp.array([3.0, -2.0])
    targets = jnp.zeros((1, 2)) + 100.0
    keys = jax.random.split(jax.random.PRNGKey(2), 3000)
    rate = 0.02  # 2 expected false alarms in 100 m^2
    f = jax.jit(
        jax.vmap(
            lambda k: measure(
                k, sensor, targets, jnp.array([True]), cam, p_d=1.0, max_meas=16, clutter_rate=rate
            )
        )
    )
    scans, from_t, _ = f(keys)
    counts = np.asarray(scans.valid).sum(1)
    assert abs(counts.mean() - 2.0) < 4 * np.sqrt(2.0 / 3000)
    assert abs(counts.var() - 2.0) < 0.3
    z = np.asarray(scans.z)[np.asarray(scans.valid)]
    assert np.all(np.abs(z - np.asarray(sensor)) <= 5.0 + 1e-5)
    assert not np.any(np.asarray(from_t))


# ---------------------------------------------------------------------------------------------
# entry-level closed forms (shared with the fused Q kernel) against the matrix code and numpy
# ---------------------------------------------------------------------------------------------

#: Offsets target - sensor: generic, on an axis, diagonal, and the sensor on the target.
OFFSETS = np.array([[3.0, -4.0], [0.0, 7.5], [-12.0, 0.0], [2.0, 2.0], [0.0, 0.0], [-0.3, 0.1]])


@pytest.mark.parametrize("form", ["bearing", "difference"])
def test_noise_inv_entries_are_the_inverse_of_noise_cov(x64, form):
    from jaxmtt.sensors.camera import noise_inv_entries

    alpha, r0 = 1.7, 0.5
    dx, dy = jnp.asarray(OFFSETS[:, 0]), jnp.asarray(OFFSETS[:, 1])
    i00, i01, i11 = (np.asarray(e) for e in noise_inv_entries(dx, dy, alpha, r0, form=form))
    sensor = np.array([10.0, 20.0])
    for k, d in enumerate(OFFSETS):
        R = np.asarray(noise_cov(jnp.asarray(sensor), jnp.asarray(sensor + d), alpha, r0))
        want = np.linalg.inv(R)
        got = np.array([[i00[k], i01[k]], [i01[k], i11[k]]])
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("form", ["bearing", "difference"])
def test_noise_inv_entries_weight_and_mask_broadcast(x64, form):
    from jaxmtt.sensors.camera import noise_inv_entries

    # [agents 2, offsets 6] by broadcasting an agent axis against the offsets
    alpha = jnp.asarray([[1.0], [2.5]])
    r0 = jnp.asarray([[0.5], [3.0]])
    dx, dy = jnp.asarray(OFFSETS[None, :, 0]), jnp.asarray(OFFSETS[None, :, 1])
    seen = jnp.asarray([[True, False, True, True, False, True], [False] * 3 + [True] * 3])
    got = noise_inv_entries(dx, dy, alpha, r0, seen=seen, weight=0.25, form=form)
    plain = noise_inv_entries(dx, dy, alpha, r0, form=form)
    for g, p in zip(got, plain, strict=True):
        assert g.shape == (2, 6)
        np.testing.assert_allclose(np.asarray(g), np.where(seen, 0.25 * np.asarray(p), 0.0))


def test_noise_inv_is_the_matrix_inverse_and_constants_are_the_papers(x64):
    from jaxmtt.sensors.camera import CROSS_RANGE_RATIO, RANGE_NOISE, noise_inv

    assert RANGE_NOISE == 0.1 and CROSS_RANGE_RATIO == np.pi
    s = jnp.asarray([1.0, 2.0])
    for d in OFFSETS:
        t = s + jnp.asarray(d)
        want = np.linalg.inv(np.asarray(noise_cov(s, t, 0.8, 1.0)))
        np.testing.assert_allclose(np.asarray(noise_inv(s, t, 0.8, 1.0)), want, rtol=1e-12)
    # bearing 0 (along x) at range 4: R = alpha * 0.1 * 4 * diag(1, pi)
    R = np.asarray(noise_cov(s, s + jnp.asarray([4.0, 0.0]), 0.8, 1.0))
    np.testing.assert_allclose(R, 0.8 * 0.1 * 4.0 * np.diag([1.0, np.pi]), rtol=1e-12)


def test_fov_entries_is_in_fov():
    from jaxmtt.sensors.camera import fov_entries

    p = jnp.array([0.0, 0.0])
    pts = jnp.array([[0.0, 0.0], [10.0, 10.0], [10.1, 0.0], [-10.0, 5.0], [3.0, -10.0]])
    want = np.asarray(in_fov(p, pts, 20.0))
    np.testing.assert_array_equal(np.asarray(fov_entries(pts[:, 0], pts[:, 1], 20.0)), want)
    # broadcast over cameras: FoV 20 and 5
    got = fov_entries(pts[None, :, 0], pts[None, :, 1], jnp.asarray([[20.0], [5.0]]))
    np.testing.assert_array_equal(np.asarray(got), [want, [True, False, False, False, False]])


def test_speed_scale_is_clip_speed():
    from jaxmtt.models.motion import speed_scale

    u = np.array([[1.0, -1.0], [6.0, 8.0], [0.0, 0.0], [-3.0, 4.0]])  # norms 1.41, 10, 0, 5
    sp = jnp.sqrt(jnp.asarray(u[:, 0] ** 2 + u[:, 1] ** 2))
    scale = np.asarray(speed_scale(sp, 5.0))
    np.testing.assert_allclose(scale, [1.0, 0.5, 1.0, 1.0], rtol=1e-6)
    for k in range(len(u)):
        want = np.asarray(clip_speed(jnp.asarray(u[k]), 5.0))
        np.testing.assert_allclose(u[k] * scale[k], want, rtol=1e-6)


def test_ncv_entries_are_the_matrix_prediction(x64):
    from jaxmtt.models.motion import (
        ncv_predict_cov_entries,
        ncv_predict_mean_entries,
        ncv_predict_state,
    )
    from jaxmtt.utils.linalg import sym4_from_dense, sym4_to_dense

    dt, sigma = 0.7, 1.3
    F, Q = (np.asarray(a) for a in ncv_matrices(dt, sigma))
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 4, 4))
    P = np.einsum("kij,klj->kil", A, A) + np.eye(4)
    x = rng.normal(size=(5, 4))
    got = sym4_to_dense(
        ncv_predict_cov_entries(sym4_from_dense(jnp.asarray(P)), dt, *Q[[0, 0, 2], [0, 2, 2]])
    )
    np.testing.assert_allclose(np.asarray(got), F @ P @ F.T + Q, rtol=1e-12)
    mean = ncv_predict_mean_entries(*(jnp.asarray(x[:, k]) for k in range(4)), dt)
    np.testing.assert_allclose(np.stack([np.asarray(m) for m in mean], -1), x @ F.T, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(ncv_predict_state(jnp.asarray(x), dt)), x @ F.T)
