"""The smooth Q-value's edges: soft fields of view and a soft choice in the imagined base policy.

The hard Q-value is piecewise: a sampled target is in an imagined camera's square FoV or not
(an indicator of the camera's position), and the imagined base policy flies toward ONE track
(an argmin) or ONE map cell (an argmax). Its gradient with respect to the planned velocities is
zero through the FoV almost everywhere and jumps where a choice switches, so a gradient
optimiser learns nothing from it. The soft Q-value (``planner.optimizer = "gradient"``,
``docs/planning.md``, "The gradient optimiser") replaces:

* the FoV indicator by a logistic of the signed distance to the square,
  ``sigmoid((fov / 2 - max(|dx|, |dy|)) / edge)`` (:func:`soft_square`): the sighting's
  information is weighted by it (1 deep inside, 1/2 on the edge, 0 far outside);
* the base policy's "tracks within ``d0``" test by ``sigmoid((d0 - dist) / edge)``
  (:func:`log_within`, in log space);
* the base policy's argmin over ``tr(Omega)`` (and argmax over the cells' detectable mass per
  period of flight) by a softmax of ``-log tr(Omega) / choice`` (of ``log score / choice``),
  the base velocity being the weighted mean of the base velocities toward each option
  (:func:`choice_weights`); ``log`` makes the temperature ``choice`` dimensionless.

``edge -> 0`` and ``choice -> 0`` give back the hard Q-value (away from the edges and ties:
a test checks it). Occlusion is NOT softened: the occluders hide a *target* (the sampled target
position, drawn from the belief before any candidate flies), so whether it is hidden does not
depend on the velocities and its derivative with respect to them is zero whatever its edge.
The consensus graph's range test stays hard too (it switches rarely, and the shared path runs
on a complete graph).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

if TYPE_CHECKING:
    from jaxtyping import Array, Float


class Soft(NamedTuple):
    """The widths of the soft Q-value's edges (arrays: the optimiser anneals them).

    Attributes:
        edge: Width (m) of the logistic edges of the FoV squares and of the ``d0`` disc.
        choice: Temperature of the base policy's softmax choice (dimensionless, on ``log``).
    """

    edge: Float[Array, ""]
    choice: Float[Array, ""]


def soft_square(
    dx: Float[Array, "..."], dy: Float[Array, "..."], half: Float[Array, "..."], edge
) -> Float[Array, "..."]:
    """The soft FoV test: ``sigmoid((half - max(|dx|, |dy|)) / edge)`` (broadcasting).

    ``max(|dx|, |dy|) - half`` is the square's signed distance in the max-norm (negative
    inside, zero on the boundary): the hard test is its sign (``<= 0`` inside).
    """
    return jax.nn.sigmoid((half - jnp.maximum(jnp.abs(dx), jnp.abs(dy))) / edge)


def log_within(dist: Float[Array, "..."], radius, edge) -> Float[Array, "..."]:
    """``log`` of the soft ``dist <= radius``, ``log sigmoid((radius - dist) / edge)``.

    In log space (``jax.nn.log_sigmoid``): far outside, ``sigmoid`` underflows and the chain
    rule through ``log(sigmoid(z))`` multiplies an overflowing ``1 / sigmoid`` by an underflowing
    ``sigmoid'`` (NaN); ``log_sigmoid``'s derivative is bounded.
    """
    return jax.nn.log_sigmoid((radius - dist) / edge)


def choice_weights(
    log_score: Float[Array, "..."], log_ok: Float[Array, "..."], choice, axis: int
) -> Float[Array, "..."]:
    """Softmax weights of the options along ``axis``: ``exp((log_score + log_ok) / choice)``.

    ``log_ok`` is the log of each option's soft eligibility in ``[0, 1]`` (``-inf``: not
    eligible), e.g. :func:`log_within` of ``d0``. It is inside the temperature, so an option
    ``m`` metres outside ``d0`` is down-weighted by about ``exp(-m / (edge choice))``, which
    vanishes as edge and temperature shrink together (with the eligibility outside the
    temperature, a more uncertain track outside ``d0`` would keep winning at every width).
    Where no option is eligible every weight is 0 (the hard rule's "no choice").
    ``choice -> 0`` with ``log_ok`` -> 0 or ``-inf``: the one-hot of the largest ``log_score``
    among the eligible options.
    """
    eligible = log_ok > -jnp.inf
    logits = jnp.where(eligible, (log_score + jnp.where(eligible, log_ok, 0.0)) / choice, -jnp.inf)
    top = jnp.max(logits, axis=axis, keepdims=True)
    e = jnp.where(eligible, jnp.exp(logits - jnp.where(jnp.isfinite(top), top, 0.0)), 0.0)
    total = jnp.sum(e, axis=axis, keepdims=True)
    return e / jnp.where(total > 0, total, 1.0)


def safe_log(x: Float[Array, "..."]) -> Float[Array, "..."]:
    """``log x``, and ``log tiny`` where ``x <= 0`` (a score or trace may be 0).

    The double-``where`` form: the log's derivative is never evaluated at 0 (measured: the
    ``maximum(x, tiny)`` form gave NaN gradients in the jitted soft Q-value of the map search).
    """
    return jnp.log(jnp.where(x > 0, x, jnp.finfo(x.dtype).tiny))


def safe_norm(dx: Float[Array, "..."], dy: Float[Array, "..."]) -> Float[Array, "..."]:
    """``sqrt(dx^2 + dy^2)`` whose derivative is 0, not NaN, at the origin.

    The soft path's norms (a hovering command, an agent on a cell centre); its value at the
    origin is ``sqrt(tiny)``.
    """
    d2 = dx * dx + dy * dy
    return jnp.sqrt(jnp.maximum(d2, jnp.finfo(d2.dtype).tiny))
