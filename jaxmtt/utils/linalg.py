"""Numerical safety for small dense matrices: the one place for it.

Every symmetric-positive-definite (SPD) solve or inverse in jaxmtt goes through these helpers so
that float32 results stay symmetric, finite and positive definite.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp
from jax.scipy.linalg import cho_solve

if TYPE_CHECKING:
    from jaxtyping import Array, Float

#: A finite stand-in for ``-inf`` in log-space arithmetic (keeps gradients and sums finite).
NEG_INF = -1e30


def symmetrize(a: Float[Array, "... n n"]) -> Float[Array, "... n n"]:
    """Return ``(A + A^T) / 2`` over the last two axes."""
    return 0.5 * (a + jnp.swapaxes(a, -1, -2))


def _jittered_cholesky(a: Float[Array, "n n"], jitter: float) -> Float[Array, "n n"]:
    a = symmetrize(a)
    n = a.shape[-1]
    scale = jnp.maximum(jnp.trace(a) / n, 1.0)
    return jnp.linalg.cholesky(a + (jitter * scale) * jnp.eye(n, dtype=a.dtype))


def psd_solve(
    a: Float[Array, "n n"], b: Float[Array, "n ..."], *, jitter: float = 0.0
) -> Float[Array, "n ..."]:
    """Solve ``A x = b`` for a symmetric positive-definite ``A`` by Cholesky.

    Args:
        a: SPD matrix (symmetrised before factorisation).
        b: Right-hand side, a vector or a matrix with the same leading dimension.
        jitter: Relative diagonal loading, ``A + jitter * mean(diag(A)) I``.

    Returns:
        The solution ``x``.
    """
    c = _jittered_cholesky(a, jitter)
    return cho_solve((c, True), b)


def psd_inv(a: Float[Array, "n n"], *, jitter: float = 0.0) -> Float[Array, "n n"]:
    """Inverse of an SPD matrix by Cholesky, returned exactly symmetric."""
    n = a.shape[-1]
    return symmetrize(psd_solve(a, jnp.eye(n, dtype=a.dtype), jitter=jitter))


def inv2x2(a: Float[Array, "... 2 2"]) -> Float[Array, "... 2 2"]:
    """Closed-form inverse of (a batch of) 2x2 matrices."""
    det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
    adj = jnp.stack(
        [
            jnp.stack([a[..., 1, 1], -a[..., 0, 1]], axis=-1),
            jnp.stack([-a[..., 1, 0], a[..., 0, 0]], axis=-1),
        ],
        axis=-2,
    )
    return adj / det[..., None, None]


def logdet_psd(a: Float[Array, "n n"]) -> Float[Array, ""]:
    """Log-determinant of an SPD matrix by Cholesky."""
    c = jnp.linalg.cholesky(symmetrize(a))
    return 2.0 * jnp.sum(jnp.log(jnp.diagonal(c)))


def mahalanobis_sq(
    x: Float[Array, " n"], mean: Float[Array, " n"], cov: Float[Array, "n n"]
) -> Float[Array, ""]:
    """Squared Mahalanobis distance ``(x - m)^T C^{-1} (x - m)``."""
    d = x - mean
    if cov.shape[-1] == 2:
        # closed form: (c dx^2 - 2 b dx dy + a dy^2) / (a c - b^2) for C = [[a, b], [b, c]]
        c = symmetrize(cov)
        det = c[0, 0] * c[1, 1] - c[0, 1] * c[1, 0]
        num = c[1, 1] * d[0] ** 2 - 2.0 * c[0, 1] * d[0] * d[1] + c[0, 0] * d[1] ** 2
        return jnp.where((det > 0) & (c[0, 0] > 0), num / det, jnp.nan)  # NaN if not PD
    return d @ psd_solve(cov, d)
