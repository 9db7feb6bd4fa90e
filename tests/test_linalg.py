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


def test_entrywise_sym4_forms_match_numpy(x64):
    """The fused Q kernel's closed forms (entry-wise 4x4 inverse, trace of the inverse, 2x2
    inverse, product) against ``np.linalg.inv``, on a batch of correlated SPD matrices."""
    from jaxmtt.utils.linalg import (
        Sym2,
        inv_sym2,
        inv_sym4,
        matvec_sym4,
        sym4_from_dense,
        sym4_to_dense,
        trace_inv_sym4,
    )

    rng = np.random.default_rng(11)
    A = rng.normal(size=(6, 4, 4))
    M = np.einsum("kij,klj->kil", A, A) + 0.1 * np.eye(4)
    m = sym4_from_dense(jnp.asarray(M))
    np.testing.assert_allclose(np.asarray(sym4_to_dense(m)), M, rtol=1e-15)
    want = np.linalg.inv(M)
    np.testing.assert_allclose(np.asarray(sym4_to_dense(inv_sym4(m))), want, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(trace_inv_sym4(m)), np.trace(want, axis1=1, axis2=2))
    v = rng.normal(size=(6, 4))
    got = matvec_sym4(m, tuple(jnp.asarray(v[:, k]) for k in range(4)))
    np.testing.assert_allclose(
        np.stack([np.asarray(g) for g in got], -1), np.einsum("kij,kj->ki", M, v)
    )
    s = inv_sym2(Sym2(*(jnp.asarray(M[:, i, j]) for i, j in ((0, 0), (0, 1), (1, 1)))))
    inv2 = np.linalg.inv(M[:, :2, :2])
    np.testing.assert_allclose(np.asarray(s.a), inv2[:, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(s.b), inv2[:, 0, 1], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(s.d), inv2[:, 1, 1], rtol=1e-12)
