"""Small-matrix SPD helpers against numpy (and the 2 x 2 closed-form Mahalanobis distance)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.utils.linalg import mahalanobis_sq, psd_inv, psd_solve


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + 0.1 * np.eye(n)


@pytest.mark.parametrize("n", [1, 2, 4])
def test_psd_solve_matches_numpy(x64, n):
    rng = np.random.default_rng(n)
    a = _spd(rng, n)
    b = rng.normal(size=n)
    B = rng.normal(size=(n, 3))
    np.testing.assert_allclose(
        psd_solve(jnp.asarray(a), jnp.asarray(b)), np.linalg.solve(a, b), rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(
        psd_solve(jnp.asarray(a), jnp.asarray(B)), np.linalg.solve(a, B), rtol=1e-9, atol=1e-12
    )
    inv = np.asarray(psd_inv(jnp.asarray(a)))
    np.testing.assert_allclose(inv, np.linalg.inv(a), rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(inv, inv.T)
    loaded = a + 0.01 * max(np.trace(a) / n, 1.0) * np.eye(n)
    np.testing.assert_allclose(
        psd_solve(jnp.asarray(a), jnp.asarray(b), jitter=0.01),
        np.linalg.solve(loaded, b),
        rtol=1e-9,
        atol=1e-12,
    )


@pytest.mark.parametrize("n", [2, 4])
def test_not_positive_definite_gives_nan(n):
    a = -np.eye(n, dtype=np.float32)
    assert np.all(np.isnan(np.asarray(psd_solve(jnp.asarray(a), jnp.ones(n)))))
    assert np.isnan(float(mahalanobis_sq(jnp.ones(n), jnp.zeros(n), jnp.asarray(a))))


@pytest.mark.parametrize("n", [2, 3])
def test_mahalanobis_matches_numpy(x64, n):
    rng = np.random.default_rng(10 + n)
    c = _spd(rng, n)
    x, m = rng.normal(size=n), rng.normal(size=n)
    d = x - m
    np.testing.assert_allclose(
        float(mahalanobis_sq(jnp.asarray(x), jnp.asarray(m), jnp.asarray(c))),
        d @ np.linalg.solve(c, d),
        rtol=1e-10,
    )


@pytest.mark.jitted
def test_jitted_vmapped_mahalanobis_matches_unjitted():
    rng = np.random.default_rng(3)
    c = jnp.asarray(np.stack([_spd(rng, 2) for _ in range(6)]), jnp.float32)
    x = jnp.asarray(rng.normal(size=(6, 2)), jnp.float32)
    m = jnp.zeros((6, 2), jnp.float32)
    jitted = jax.jit(jax.vmap(mahalanobis_sq))(x, m, c)
    with jax.disable_jit():
        eager = jnp.stack([mahalanobis_sq(x[k], m[k], c[k]) for k in range(6)])
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(eager), rtol=1e-5)
