"""Numerical safety for small dense matrices: the one place for it.

Every symmetric-positive-definite (SPD) solve or inverse in jaxmtt goes through these helpers so
that float32 results stay symmetric, finite and positive definite.

The second half holds the same algebra entry-wise (:class:`Sym2`, :class:`Mat2`, :class:`Sym4`,
the closed-form :func:`inv_sym4` and :func:`trace_inv_sym4`): every entry its own broadcastable
array, for the planner's fused Q kernel (``jaxmtt.planning.fused``) and the entry-level closed
forms of the model (``jaxmtt.models.motion.ncv_predict_cov_entries``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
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


# ---------------------------------------------------------------------------------------------
# Entry-wise small matrices: every entry its own (broadcastable) array
# ---------------------------------------------------------------------------------------------
# The planner's fused Q kernel (``jaxmtt.planning.fused``) and the closed forms of the model's
# canonical homes (``jaxmtt.models.motion.ncv_predict_cov_entries``) hold a small matrix as a
# tuple of entry arrays of any common broadcast shape, so XLA compiles their algebra to
# element-wise loops (no batched tiny matmuls, no LAPACK calls). The dense counterparts are
# :func:`psd_inv` and :func:`inv2x2`; the tests check these forms against ``np.linalg.inv``.


class Sym2(NamedTuple):
    """Symmetric 2x2 matrix as entry arrays."""

    a: Array  # (0, 0)
    b: Array  # (0, 1) = (1, 0)
    d: Array  # (1, 1)


class Mat2(NamedTuple):
    """General 2x2 matrix as entry arrays ``[[a, b], [c, d]]``."""

    a: Array
    b: Array
    c: Array
    d: Array


class Sym4(NamedTuple):
    """Symmetric 4x4 matrix as its position block ``pp``, cross block ``pv`` and velocity ``vv``."""

    pp: Sym2
    pv: Mat2
    vv: Sym2


def axis_sum(x: Array, axis: int) -> Array:
    """Sum over a short axis as element-wise adds of its slices, in order.

    XLA CPU compiles a reduce over a non-minor axis of the entry layouts (batch trailing) to a
    slow loop; the adds fuse with their producers.
    """
    parts = [jax.lax.index_in_dim(x, i, axis, keepdims=False) for i in range(x.shape[axis])]
    out = parts[0]
    for p in parts[1:]:
        out = out + p
    return out


def inv_sym2(m: Sym2) -> Sym2:
    """Closed-form inverse of a symmetric 2x2 matrix (entry-wise :func:`inv2x2`)."""
    det = m.a * m.d - m.b * m.b
    r = 1.0 / det
    return Sym2(m.d * r, -m.b * r, m.a * r)


def mul2(x: Mat2, y: Mat2) -> Mat2:
    """Product ``x y`` of two 2x2 matrices."""
    return Mat2(
        x.a * y.a + x.b * y.c,
        x.a * y.b + x.b * y.d,
        x.c * y.a + x.d * y.c,
        x.c * y.b + x.d * y.d,
    )


def full2(s: Sym2) -> Mat2:
    """A symmetric 2x2 matrix as a general one."""
    return Mat2(s.a, s.b, s.b, s.d)


def transpose2(x: Mat2) -> Mat2:
    """Transpose of a 2x2 matrix."""
    return Mat2(x.a, x.c, x.b, x.d)


def sym_part2(x: Mat2) -> Sym2:
    """Symmetric part ``(x + x^T) / 2`` of a 2x2 matrix."""
    return Sym2(x.a, 0.5 * (x.b + x.c), x.d)


def sym4_sub(m: Sym4, pp: Sym2, pv: Mat2, vv: Sym2) -> Sym4:
    """``m - [[pp, pv], [pv^T, vv]]`` entry by entry (a covariance update's subtraction)."""
    return Sym4(
        Sym2(m.pp.a - pp.a, m.pp.b - pp.b, m.pp.d - pp.d),
        Mat2(*(a - b for a, b in zip(m.pv, pv, strict=True))),
        Sym2(m.vv.a - vv.a, m.vv.b - vv.b, m.vv.d - vv.d),
    )


def gain_step(mean, gp: Mat2, gv: Mat2, rx: Array, ry: Array) -> tuple[Array, Array, Array, Array]:
    """``mean + [gp; gv] (rx, ry)``: a 4-vector plus a 4 x 2 gain times a 2-vector.

    ``gp`` holds the gain's position rows, ``gv`` its velocity rows; ``(rx, ry)`` is an
    innovation.
    """
    return (
        mean[0] + gp.a * rx + gp.b * ry,
        mean[1] + gp.c * rx + gp.d * ry,
        mean[2] + gv.a * rx + gv.b * ry,
        mean[3] + gv.c * rx + gv.d * ry,
    )


def inv_sym4(m: Sym4) -> Sym4:
    """Inverse of an SPD 4x4 matrix by blocks: ``S = A - B D^-1 B^T`` (Schur complement).

    The entry-wise counterpart of :func:`psd_inv` for 4x4 matrices (used by the fused Q kernel).
    """
    d_inv = inv_sym2(m.vv)
    K = mul2(m.pv, full2(d_inv))  # B D^-1
    s = sym_part2(mul2(K, transpose2(m.pv)))
    s_inv = inv_sym2(Sym2(m.pp.a - s.a, m.pp.b - s.b, m.pp.d - s.d))
    pv = mul2(full2(s_inv), K)  # S^-1 B D^-1
    vv = sym_part2(mul2(transpose2(K), pv))  # D^-1 B^T S^-1 B D^-1
    return Sym4(
        pp=s_inv,
        pv=Mat2(-pv.a, -pv.b, -pv.c, -pv.d),
        vv=Sym2(d_inv.a + vv.a, d_inv.b + vv.b, d_inv.d + vv.d),
    )


def trace_inv_sym4(m: Sym4) -> Array:
    """``tr(m^-1)`` of an SPD 4x4 matrix by blocks, without forming the inverse.

    With ``K = B D^-1`` and ``S = A - K B^T``: ``tr = tr(S^-1) + tr(D^-1) + tr(K^T S^-1 K)``.
    """
    d_inv = inv_sym2(m.vv)
    K = mul2(m.pv, full2(d_inv))
    s = sym_part2(mul2(K, transpose2(m.pv)))
    sa, sb, sd = m.pp.a - s.a, m.pp.b - s.b, m.pp.d - s.d
    r = 1.0 / (sa * sd - sb * sb)
    # K K^T (symmetric) against S^-1 = [[sd, -sb], [-sb, sa]] / det
    kk_a = K.a * K.a + K.b * K.b
    kk_b = K.a * K.c + K.b * K.d
    kk_d = K.c * K.c + K.d * K.d
    return (sd + sa + sd * kk_a - 2.0 * sb * kk_b + sa * kk_d) * r + d_inv.a + d_inv.d


def matvec_sym4(m: Sym4, v: tuple[Array, Array, Array, Array]) -> tuple[Array, Array, Array, Array]:
    """``m v`` for a symmetric 4x4 matrix and a 4-vector of entry arrays."""
    x, y, vx, vy = v
    return (
        m.pp.a * x + m.pp.b * y + m.pv.a * vx + m.pv.b * vy,
        m.pp.b * x + m.pp.d * y + m.pv.c * vx + m.pv.d * vy,
        m.pv.a * x + m.pv.c * y + m.vv.a * vx + m.vv.b * vy,
        m.pv.b * x + m.pv.d * y + m.vv.b * vx + m.vv.d * vy,
    )


def sym4_from_dense(m: Float[Array, "... 4 4"]) -> Sym4:
    """The entries of (a batch of) 4x4 matrices, the off-diagonal blocks' pairs averaged."""

    def s(i, j):
        return 0.5 * (m[..., i, j] + m[..., j, i])

    return Sym4(
        pp=Sym2(m[..., 0, 0], s(0, 1), m[..., 1, 1]),
        pv=Mat2(m[..., 0, 2], m[..., 0, 3], m[..., 1, 2], m[..., 1, 3]),
        vv=Sym2(m[..., 2, 2], s(2, 3), m[..., 3, 3]),
    )


def sym4_to_dense(m: Sym4) -> Float[Array, "... 4 4"]:
    """The dense ``[..., 4, 4]`` matrix of :class:`Sym4` entries (for checks and references)."""
    pp, pv, vv = (jax.tree.map(jnp.asarray, x) for x in m)
    rows = [
        [pp.a, pp.b, pv.a, pv.b],
        [pp.b, pp.d, pv.c, pv.d],
        [pv.a, pv.c, vv.a, vv.b],
        [pv.b, pv.d, vv.b, vv.d],
    ]
    shape = jnp.broadcast_shapes(*(jnp.shape(e) for row in rows for e in row))
    return jnp.stack(
        [jnp.stack([jnp.broadcast_to(e, shape) for e in row], axis=-1) for row in rows], axis=-2
    )
