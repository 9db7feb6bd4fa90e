"""OSPA and GOSPA distances between masked, fixed-capacity point sets, in JAX.

**OSPA** (Schuhmacher, Vo & Vo 2008) of order ``p >= 1`` with cut-off ``c > 0`` between finite
sets ``X = {x_1..x_n}`` and ``Y = {y_1..y_m}`` with ``n <= m`` (swap the roles otherwise), using
the cut-off base distance ``d^(c)(x, y) = min(c, ||x - y||_2)``::

    OSPA(X, Y) = ( (1/m) * ( min_pi sum_{i=1}^{n} d^(c)(x_i, y_pi(i))^p + c^p (m - n) ) )^(1/p)

over injections ``pi`` from ``X`` into ``Y``. It splits into a localisation and a cardinality
component with ``OSPA^p = loc^p + card^p``::

    loc  = ( (1/m) * min_pi sum_i d^(c)(x_i, y_pi(i))^p )^(1/p),   card = ( c^p (m - n) / m )^(1/p).

Conventions: ``OSPA(empty, empty) = 0`` (all components 0); ``OSPA(X, empty) = c`` for non-empty
``X`` (localisation 0, cardinality ``c``). OSPA is a metric bounded by ``c``.

**GOSPA** (Rahmathullah, Garcia-Fernandez & Svensson 2017) with ``0 < alpha <= 2``::

    GOSPA(X, Y) = ( min_pi sum_{i=1}^{n} d^(c)(x_i, y_pi(i))^p + (c^p / alpha) (m - n) )^(1/p),

not normalised by ``m``; for ``alpha = 2`` it equals the assignment form
``(sum_{assigned, d < c} d^p + (c^p / 2) (#missed + #false))^(1/p)``.

The optimal ``pi`` is found by :func:`jaxmtt.utils.assignment.linear_assignment` on the cost matrix
``d^(c)(x_i, y_j)^p`` restricted to the valid points (an auction whose total is within a relative
``~1e-9`` (float64) / ``~4e-6 K`` (float32) of the cost spread ``c^p`` of the optimum).

All functions take points padded to fixed capacities with validity masks, are pure, and work under
``jax.jit`` and ``jax.vmap``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import jax.numpy as jnp

from jaxmtt.utils.assignment import linear_assignment

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float


def _check(c: float, p: float) -> None:
    if not (c > 0 and math.isfinite(c)):
        raise ValueError(f"c (cut-off) must be finite and > 0, got {c}")
    if not (p >= 1 and math.isfinite(p)):
        raise ValueError(f"p (order) must be finite and >= 1, got {p}")


def _pairwise_distance(x: Float[Array, "n d"], y: Float[Array, "m d"]) -> Float[Array, "n m"]:
    """Euclidean distances ``||x_i - y_j||``, with a finite gradient at coincident points."""
    diff = x[:, None, :] - y[None, :, :]
    sq = jnp.sum(diff * diff, axis=-1)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def _assigned_cutoff_cost(
    x: Float[Array, "n d"],
    x_valid: Bool[Array, " n"],
    y: Float[Array, "m d"],
    y_valid: Bool[Array, " m"],
    c: float,
    p: float,
) -> tuple[Float[Array, ""], Float[Array, ""], Float[Array, ""]]:
    """Optimal ``sum_i d^(c)(x_i, y_pi(i))^p`` and the valid cardinalities ``(n_x, n_y)``."""
    x = jnp.asarray(x)
    y = jnp.asarray(y)
    dtype = jnp.result_type(x.dtype, y.dtype, float)
    x = x.astype(dtype)
    y = y.astype(dtype)
    x_valid = jnp.asarray(x_valid, dtype=bool)
    y_valid = jnp.asarray(y_valid, dtype=bool)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(
            f"x and y must be [n, d] and [m, d] point arrays, got {x.shape}, {y.shape}"
        )
    if x_valid.shape != x.shape[:1] or y_valid.shape != y.shape[:1]:
        raise ValueError(
            f"x_valid/y_valid must have shapes ({x.shape[0]},)/({y.shape[0]},), "
            f"got {x_valid.shape}/{y_valid.shape}"
        )
    n_x = jnp.sum(x_valid).astype(dtype)
    n_y = jnp.sum(y_valid).astype(dtype)
    if x.shape[0] == 0 or y.shape[0] == 0:
        return jnp.zeros((), dtype), n_x, n_y
    cost = jnp.minimum(_pairwise_distance(x, y), c) ** p
    row_to_col = linear_assignment(cost, x_valid, y_valid)
    assigned = row_to_col >= 0
    col = jnp.clip(row_to_col, 0, y.shape[0] - 1)
    picked = jnp.take_along_axis(cost, col[:, None], axis=1)[:, 0]
    return jnp.sum(jnp.where(assigned, picked, 0.0)), n_x, n_y


def _root(value: Float[Array, ""], p: float) -> Float[Array, ""]:
    """``value^(1/p)`` for ``value >= 0``, with a finite gradient at 0."""
    positive = value > 0
    return jnp.where(positive, jnp.where(positive, value, 1.0) ** (1.0 / p), 0.0)


def ospa_components(
    x: Float[Array, "n d"],
    x_valid: Bool[Array, " n"],
    y: Float[Array, "m d"],
    y_valid: Bool[Array, " m"],
    *,
    c: float = 40.0,
    p: float = 2.0,
) -> tuple[Float[Array, ""], Float[Array, ""], Float[Array, ""]]:
    """OSPA distance and its localisation and cardinality components.

    With ``n = min(|X|, |Y|)``, ``m = max(|X|, |Y|)`` and ``A = min_pi sum d^(c)(x, y_pi)^p`` over
    the optimal assignment of the smaller set into the larger::

        loc = (A / m)^(1/p),  card = (c^p (m - n) / m)^(1/p),  total = (loc^p + card^p)^(1/p).

    Both sets empty gives ``(0, 0, 0)``; exactly one empty gives ``(c, 0, c)``.

    Args:
        x: Points of the first set (e.g. estimates), padded, shape ``[n, d]``.
        x_valid: Which rows of ``x`` are points.
        y: Points of the second set (e.g. ground truth), padded, shape ``[m, d]``.
        y_valid: Which rows of ``y`` are points.
        c: Cut-off ``c > 0`` (paper default 40).
        p: Order ``1 <= p < inf`` (paper default 2).

    Returns:
        ``(total, localisation, cardinality)`` with ``total^p = localisation^p + cardinality^p``.

    Raises:
        ValueError: If ``c <= 0``, ``p < 1``, either is not finite, or shapes do not match.
    """
    _check(c, p)
    assigned, n_x, n_y = _assigned_cutoff_cost(x, x_valid, y, y_valid, c, p)
    n_max = jnp.maximum(n_x, n_y)
    n_min = jnp.minimum(n_x, n_y)
    safe_max = jnp.maximum(n_max, 1.0)
    loc_p = jnp.where(n_max > 0, assigned / safe_max, 0.0)
    card_p = jnp.where(n_max > 0, (c**p) * (n_max - n_min) / safe_max, 0.0)
    return _root(loc_p + card_p, p), _root(loc_p, p), _root(card_p, p)


def ospa(
    x: Float[Array, "n d"],
    x_valid: Bool[Array, " n"],
    y: Float[Array, "m d"],
    y_valid: Bool[Array, " m"],
    *,
    c: float = 40.0,
    p: float = 2.0,
) -> Float[Array, ""]:
    """OSPA distance of order ``p`` with cut-off ``c`` between two masked point sets.

    ``OSPA(X, Y) = ((1/m) (min_pi sum_{i<=n} min(c, ||x_i - y_pi(i)||)^p + c^p (m - n)))^(1/p)``
    for ``n = min(|X|, |Y|)``, ``m = max(|X|, |Y|)``; ``0`` if both sets are empty and ``c`` if
    exactly one is. See :func:`ospa_components`.

    Args:
        x: Points of the first set (e.g. estimates), padded, shape ``[n, d]``.
        x_valid: Which rows of ``x`` are points.
        y: Points of the second set (e.g. ground truth), padded, shape ``[m, d]``.
        y_valid: Which rows of ``y`` are points.
        c: Cut-off ``c > 0`` (paper default 40).
        p: Order ``1 <= p < inf`` (paper default 2).

    Returns:
        The OSPA distance, a scalar in ``[0, c]``.

    Raises:
        ValueError: If ``c <= 0``, ``p < 1``, either is not finite, or shapes do not match.
    """
    return ospa_components(x, x_valid, y, y_valid, c=c, p=p)[0]


def gospa(
    x: Float[Array, "n d"],
    x_valid: Bool[Array, " n"],
    y: Float[Array, "m d"],
    y_valid: Bool[Array, " m"],
    *,
    c: float = 40.0,
    p: float = 2.0,
    alpha: float = 2.0,
) -> Float[Array, ""]:
    """GOSPA distance (Rahmathullah et al. 2017) between two masked point sets.

    ``GOSPA(X, Y) = (min_pi sum_{i<=n} min(c, ||x_i - y_pi(i)||)^p + (c^p / alpha)(m - n))^(1/p)``
    for ``n = min(|X|, |Y|)``, ``m = max(|X|, |Y|)`` (not normalised; ``0`` for two empty sets).
    With ``alpha = 2`` this is ``(localisation + (c^p / 2)(#missed + #false))^(1/p)``, where
    pairs at distance ``>= c`` count as one missed and one false object.

    Args:
        x: Points of the first set (e.g. estimates), padded, shape ``[n, d]``.
        x_valid: Which rows of ``x`` are points.
        y: Points of the second set (e.g. ground truth), padded, shape ``[m, d]``.
        y_valid: Which rows of ``y`` are points.
        c: Cut-off ``c > 0``.
        p: Order ``1 <= p < inf``.
        alpha: Cardinality-penalty exponent ``0 < alpha <= 2`` (2 is the usual choice).

    Returns:
        The GOSPA distance, a non-negative scalar.

    Raises:
        ValueError: If ``c <= 0``, ``p < 1``, ``alpha`` outside ``(0, 2]``, or shapes mismatch.
    """
    _check(c, p)
    if not 0 < alpha <= 2:
        raise ValueError(f"alpha must be in (0, 2], got {alpha}")
    assigned, n_x, n_y = _assigned_cutoff_cost(x, x_valid, y, y_valid, c, p)
    unmatched = jnp.abs(n_x - n_y)
    return _root(assigned + (c**p / alpha) * unmatched, p)
