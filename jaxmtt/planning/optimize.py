"""The planners' optimisers (``planner.optimizer``): DE, projected gradient ascent, or both.

Every rollout planner (agent-by-agent, all-at-once, the NBO family) hands its objective to
:func:`maximize` as ``values(v, soft=None) -> [P]`` on a population of velocities ``v [P, m, 2]``
(``m`` velocity pairs: one per agent, or per agent and period for NBO), with its DE box in
polar form (:func:`jaxmtt.planning.de.polar_bounds`) and its seeds. ``soft = None`` is the hard
Q-value (decisions are scored and reported on it); a :class:`jaxmtt.planning.soft.Soft` gives
the smooth one.

* ``"de"``: :func:`jaxmtt.planning.de.maximize_with_initial` on ``values(polar_to_velocity(x))``
  (the published planners, unchanged).
* ``"gradient"``: from ``K`` starts (the seeds, the extra starts, the rest uniform in the box),
  ``planner.gradient_steps`` steps of Adam on the soft Q-value, all starts at once (one call of
  the value-and-gradient per step, vmapped over the starts by the population axis). Each step
  moves each velocity by about ``gradient_lr * v_max`` and projects it back onto the disc
  ``|v| <= v_max`` (the Q-value clips faster commands, so outside the disc it is flat). The edge
  width decays geometrically from ``soft_edge`` to ``soft_edge_final`` (the choice temperature
  with it), so the last steps climb nearly the hard Q-value. Every iterate of every start, the
  starts included, is then scored with the hard Q-value in ONE call, and the best is returned:
  never worse than a seed (so agent-by-agent's improvement property holds).
* ``"de+gradient"``: DE as ``"de"``, then the gradient phase with DE's best as one more start;
  the result is the better of DE's best and the best iterate.

Velocities, not DE's polar coordinates, are the gradient's variables: the polar map has no
derivative in the heading at speed 0 and a cut in the heading box.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.models.motion import speed_scale
from jaxmtt.planning import de
from jaxmtt.planning.soft import Soft

if TYPE_CHECKING:
    from collections.abc import Callable

    from jaxtyping import Array, Float

    from jaxmtt.config import Scenario

#: Adam's moment decays and its denominator's floor (Kingma & Ba's defaults).
ADAM_B1, ADAM_B2, ADAM_EPS = 0.9, 0.999, 1e-8


class Maximum(NamedTuple):
    """What an optimisation found.

    Attributes:
        best_v: The best velocities ``[m, 2]``.
        best_f: Their hard value.
        seed_f: The hard value of each seed ``[S]`` (the first: the base action): DE's own
            evaluation with ``"de"``, the scoring of the iterates (whose first rows are the
            seeds) otherwise.
    """

    best_v: Float[Array, "m 2"]
    best_f: Float[Array, ""]
    seed_f: Float[Array, " S"]


def _project(v: Float[Array, "... m 2"], v_max: Float[Array, " m"]) -> Float[Array, "... m 2"]:
    """The nearest point of the discs ``|v_j| <= v_max_j`` (the motion model's clip rule)."""
    return v * speed_scale(jnp.sqrt(jnp.sum(v * v, axis=-1)), v_max)[..., None]


def anneal(pl, steps: int, dtype) -> Soft:
    """The soft edges of every step: geometric from ``soft_edge`` to ``soft_edge_final``.

    One step: ``soft_edge`` (the first step's width).
    """
    frac = jnp.arange(steps, dtype=dtype) / max(steps - 1, 1)
    ratio = (pl.soft_edge_final / pl.soft_edge) ** frac
    return Soft(edge=pl.soft_edge * ratio, choice=pl.soft_choice * ratio)


def ascend(
    values: Callable,
    starts: Float[Array, "K m 2"],
    v_max: Float[Array, " m"],
    scenario: Scenario,
) -> Float[Array, "G1 K m 2"]:
    """Projected Adam ascent of the soft ``values`` from every start: all iterates.

    Returns the ``gradient_steps + 1`` iterates (index 0: the projected starts). A non-finite
    gradient entry (the soft Q-value's square roots at a zero distance) counts as 0.
    """
    pl = scenario.planner
    lr = pl.gradient_lr * v_max[:, None]

    def total(v, soft):
        return jnp.sum(values(v, soft))

    grad = jax.grad(total)
    x0 = _project(starts, v_max)

    def step(carry, soft):
        x, m, s, t = carry
        g = grad(x, soft)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        t = t + 1
        m = ADAM_B1 * m + (1 - ADAM_B1) * g
        s = ADAM_B2 * s + (1 - ADAM_B2) * g * g
        mh = m / (1 - ADAM_B1**t)
        sh = s / (1 - ADAM_B2**t)
        x = _project(x + lr * mh / (jnp.sqrt(sh) + ADAM_EPS), v_max)
        return (x, m, s, t), x

    zeros = jnp.zeros_like(x0)
    carry = (x0, zeros, zeros, jnp.zeros((), x0.dtype))
    _, xs = jax.lax.scan(step, carry, anneal(pl, pl.gradient_steps, x0.dtype))
    return jnp.concatenate([x0[None], xs], axis=0)


def maximize(
    key: jax.Array,
    values: Callable,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: de.DESettings,
    scenario: Scenario,
    *,
    seeds: Float[Array, "S D"],
    extra: Float[Array, "E m 2"] | None = None,
) -> Maximum:
    """Maximise ``values`` with ``planner.optimizer`` (see the module docstring).

    Args:
        key: PRNG key of the optimisation (DE's key, as before this module existed).
        values: ``values(v [P, m, 2], soft=None) -> [P]``, the hard value, or the soft one.
        lower: DE's polar box, lower ``[D = 2 m]`` (speed 0, heading centre - pi).
        upper: Its upper bounds (``v_max``, heading centre + pi).
        settings: DE's settings.
        scenario: Static configuration (``planner.optimizer`` and the gradient settings).
        seeds: DE's seeds in polar form ``[S, D]`` (the first is the base action).
        extra: More starts of the gradient phase, as velocities ``[E, m, 2]`` (MCR: the action
            flown last); ignored by ``"de"``.

    Returns:
        The best velocities, their hard value and the hard value of each seed.
    """
    pl = scenario.planner
    S = seeds.shape[0]
    m = lower.shape[0] // 2

    def hard(pop):
        return values(de.polar_to_velocity(pop))

    if pl.optimizer == "de":
        res, f0 = de.maximize_with_initial(key, hard, lower, upper, settings, seeds=seeds)
        return Maximum(de.polar_to_velocity(res.best_x), res.best_f, f0[:S])
    fixed = [de.polar_to_velocity(jnp.clip(seeds, lower, upper))]
    if pl.optimizer == "de+gradient":
        res, _ = de.maximize_with_initial(key, hard, lower, upper, settings, seeds=seeds)
        de_v = de.polar_to_velocity(res.best_x)
        fixed.append(de_v[None])
    if extra is not None:
        fixed.append(extra)
    fixed = jnp.concatenate(fixed, axis=0)
    n_rand = max(pl.gradient_starts - fixed.shape[0], 0)
    if n_rand:
        u = jax.random.uniform(jax.random.fold_in(key, 1), (n_rand, lower.shape[0]))
        fixed = jnp.concatenate([fixed, de.polar_to_velocity(lower + u * (upper - lower))], 0)
    v_max = upper[0::2]
    xs = ascend(values, fixed, v_max, scenario)  # [G + 1, K, m, 2]
    cand = xs.reshape(-1, m, 2)
    f = values(cand)
    f = jnp.where(jnp.isnan(f), -jnp.inf, f)
    best = jnp.argmax(f)
    best_v, best_f = cand[best], f[best]
    if pl.optimizer == "de+gradient":
        take = best_f > res.best_f
        best_v = jnp.where(take, best_v, de_v)
        best_f = jnp.where(take, best_f, res.best_f)
    return Maximum(best_v, best_f, f[:S])
