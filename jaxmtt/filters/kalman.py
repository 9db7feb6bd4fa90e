"""Kalman filter for one Gaussian track, in covariance and information form.

Stone Soup vocabulary: :func:`predict` is the predictor, :func:`update` the updater.
All functions act on one track; vmap them over tracks and agents at the call site.

Covariance form::

    predict:  x- = F x,          P- = F P F^T + Q
    update:   S = H P- H^T + R,  K = P- H^T S^-1,  x+ = x- + K (z - H x-)
              P+ = (I - K H) P- (I - K H)^T + K R K^T        (Joseph form)

Information form, ``Omega = P^-1``, ``q = Omega x``::

    update:   Omega+ = Omega- + H^T R^-1 H,  q+ = q- + H^T R^-1 z

All returned covariances are symmetrised; the Joseph form keeps them positive definite in float32.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from jaxmtt.utils.linalg import psd_inv, psd_solve, symmetrize

if TYPE_CHECKING:
    from jaxtyping import Array, Float


def predict(
    mean: Float[Array, " n"],
    cov: Float[Array, "n n"],
    F: Float[Array, "n n"],
    Q: Float[Array, "n n"],
) -> tuple[Float[Array, " n"], Float[Array, "n n"]]:
    """Kalman prediction ``(F x, F P F^T + Q)``."""
    return F @ mean, symmetrize(F @ cov @ F.T + Q)


def innovation(
    mean: Float[Array, " n"],
    cov: Float[Array, "n n"],
    H: Float[Array, "m n"],
    R: Float[Array, "m m"],
) -> tuple[Float[Array, " m"], Float[Array, "m m"]]:
    """Predicted measurement ``H x`` and innovation covariance ``S = H P H^T + R``."""
    return H @ mean, symmetrize(H @ cov @ H.T + R)


def gain(
    cov: Float[Array, "n n"], H: Float[Array, "m n"], S: Float[Array, "m m"]
) -> Float[Array, "n m"]:
    """Kalman gain ``K = P H^T S^-1`` (solved, not inverted)."""
    return psd_solve(S, H @ cov).T


def joseph_cov(
    cov: Float[Array, "n n"], K: Float[Array, "n m"], H: Float[Array, "m n"], R: Float[Array, "m m"]
) -> Float[Array, "n n"]:
    """Joseph-form updated covariance ``(I - K H) P (I - K H)^T + K R K^T``."""
    A = jnp.eye(cov.shape[0], dtype=cov.dtype) - K @ H
    return symmetrize(A @ cov @ A.T + K @ R @ K.T)


def update(
    mean: Float[Array, " n"],
    cov: Float[Array, "n n"],
    z: Float[Array, " m"],
    R: Float[Array, "m m"],
    H: Float[Array, "m n"],
) -> tuple[Float[Array, " n"], Float[Array, "n n"]]:
    """Kalman measurement update in covariance (Joseph) form.

    Args:
        mean: Prior mean ``x-``.
        cov: Prior covariance ``P-``.
        z: Measurement.
        R: Measurement noise covariance.
        H: Measurement matrix.

    Returns:
        Posterior ``(x+, P+)``.
    """
    z_pred, S = innovation(mean, cov, H, R)
    K = gain(cov, H, S)
    return mean + K @ (z - z_pred), joseph_cov(cov, K, H, R)


def to_information(
    mean: Float[Array, " n"], cov: Float[Array, "n n"]
) -> tuple[Float[Array, "n n"], Float[Array, " n"]]:
    """``(Omega, q) = (P^-1, P^-1 x)``."""
    omega = psd_inv(cov)
    return omega, omega @ mean


def from_information(
    omega: Float[Array, "n n"], q: Float[Array, " n"]
) -> tuple[Float[Array, " n"], Float[Array, "n n"]]:
    """``(x, P) = (Omega^-1 q, Omega^-1)``."""
    cov = psd_inv(omega)
    return cov @ q, cov


def information_update(
    omega: Float[Array, "n n"],
    q: Float[Array, " n"],
    z: Float[Array, " m"],
    R: Float[Array, "m m"],
    H: Float[Array, "m n"],
) -> tuple[Float[Array, "n n"], Float[Array, " n"]]:
    """Information-form update ``Omega + H^T R^-1 H``, ``q + H^T R^-1 z``."""
    HtRinv = psd_solve(R, H).T
    return symmetrize(omega + HtRinv @ H), q + HtRinv @ z


def information_predict(
    omega: Float[Array, "n n"],
    q: Float[Array, " n"],
    F: Float[Array, "n n"],
    Q: Float[Array, "n n"],
) -> tuple[Float[Array, "n n"], Float[Array, " n"]]:
    """Information-form prediction, through the covariance form (reference implementation)."""
    mean, cov = from_information(omega, q)
    mean, cov = predict(mean, cov, F, Q)
    return to_information(mean, cov)
