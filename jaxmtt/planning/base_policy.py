"""The paper's base policy: proximal tracking of the most uncertain track.

For agent ``i`` (the paper's eqs. 12-13): among its CONFIRMED tracks whose estimated position lies
within ``d0`` of the agent, pick the one with the largest uncertainty, i.e. the smallest trace of
the information matrix ``tr(Omega) = tr(P^-1)``, and fly toward it at speed ``v0``.

Two deliberate departures from the printed formula, both settings:

* **Sign.** Eq. 13 reads ``v0 (s - x) / |s - x|``, which points *away* from the track (the agent
  would flee the target it wants to observe). The text says "move towards", so the default is
  ``sign = "toward"``: ``v0 (x - s) / |x - s|``. ``sign = "paper"`` reproduces the printed formula.
* **No overshoot.** The speed is ``min(v0, |x - s| / period)``, so that over one control period
  the agent stops on top of the track instead of flying past it (a pure ``v0`` command would
  oscillate around a slow target).

With no eligible track the agent hovers (zero velocity).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxmtt.types import CONFIRMED, TrackTable
from jaxmtt.utils.linalg import psd_inv

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

SIGNS = ("toward", "paper")


def check_sign(sign: str) -> None:
    """Validate the base-policy sign setting."""
    if sign not in SIGNS:
        raise ValueError(f"base_policy_sign = {sign!r} is not allowed: choose one of {list(SIGNS)}")


def base_velocity(
    agent_pos: Float[Array, "2"],
    track_pos: Float[Array, "T 2"],
    info_trace: Float[Array, " T"],
    eligible: Bool[Array, " T"],
    *,
    v0: float | Float[Array, ""],
    d0: float | Float[Array, ""],
    period: float,
    sign: str = "toward",
) -> Float[Array, "2"]:
    """Base-policy velocity of one agent from track positions and information traces.

    Args:
        agent_pos: The agent's position.
        track_pos: Estimated track positions.
        info_trace: ``tr(Omega)`` of each track (smaller = more uncertain).
        eligible: Tracks the agent may choose (its confirmed tracks).
        v0: Base speed (m/s).
        d0: Radius within which tracks are considered (m).
        period: Control period (s), for the no-overshoot speed limit.
        sign: ``"toward"`` (default) or ``"paper"`` (the printed, reversed formula).

    Returns:
        The commanded velocity ``[2]``.
    """
    check_sign(sign)
    d = track_pos - agent_pos
    dist = jnp.sqrt(jnp.sum(d * d, axis=-1))
    ok = eligible & (dist <= d0)
    big = jnp.asarray(jnp.finfo(info_trace.dtype).max, info_trace.dtype)
    t_star = jnp.argmin(jnp.where(ok, info_trace, big))
    has = jnp.any(ok)
    dist_t = dist[t_star]
    direction = d[t_star] / jnp.where(dist_t > 0, dist_t, 1.0)
    if sign == "paper":
        speed = jnp.asarray(v0, direction.dtype)
        direction = -direction
    else:
        speed = jnp.minimum(v0, dist_t / period)
    return jnp.where(has & (dist_t > 0), speed * direction, 0.0)


def info_traces(table: TrackTable) -> Float[Array, " T"]:
    """``tr(P^-1)`` of every slot (finite filler for empty slots)."""
    return jax.vmap(lambda P: jnp.trace(psd_inv(P)))(table.cov)


def base_policy(
    agent_pos: Float[Array, "2"],
    table: TrackTable,
    *,
    v0: float | Float[Array, ""],
    d0: float | Float[Array, ""],
    period: float,
    sign: str = "toward",
) -> Float[Array, "2"]:
    """:func:`base_velocity` on an agent's (post-consensus) track table."""
    return base_velocity(
        agent_pos,
        table.mean[:, :2],
        info_traces(table),
        table.status == CONFIRMED,
        v0=v0,
        d0=d0,
        period=period,
        sign=sign,
    )
