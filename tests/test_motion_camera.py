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
