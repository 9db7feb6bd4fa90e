"""Which targets the fleet holds: is every target near some agent's confirmed track?

OSPA mixes localisation and cardinality; a planner that loses a target shows it as a plateau near
``c / K^(1/p)``. The *held* metric says it directly: target ``k`` is **held** at an instant when
some agent has a CONFIRMED track (coasting tracks included: a track is an estimate) whose position
lies within ``radius`` (10 m by default) of the target. The fleet holds **all** targets when every
target that exists is held. ``jaxmtt report`` prints the fraction of the epochs after t = 20 s in
which all targets are held ("all held").

Written with ``jax.numpy`` on arrays with any leading batch shape; numpy arrays work too.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

#: Default distance (m) within which a confirmed track holds a target.
HELD_RADIUS = 10.0


def targets_held(
    track_pos: Float[Array, "... n T 2"],
    track_ok: Bool[Array, "... n T"],
    target_pos: Float[Array, "... K 2"],
    target_exists: Bool[Array, "... K"],
    *,
    radius: float = HELD_RADIUS,
) -> Bool[Array, "... K"]:
    """Whether each existing target has some agent's valid track within ``radius``.

    Args:
        track_pos: Track positions of every agent.
        track_ok: Which tracks count (normally ``status == CONFIRMED``).
        target_pos: Target positions.
        target_exists: Which targets exist (a target that does not exist is never held).
        radius: Distance (m) within which a track holds a target, > 0.

    Returns:
        ``held[..., K]``.
    """
    d = track_pos[..., :, :, None, :] - target_pos[..., None, None, :, :]  # [..., n, T, K, 2]
    near = jnp.sum(d * d, axis=-1) <= radius * radius
    near = near & track_ok[..., :, :, None]
    return jnp.any(near, axis=(-3, -2)) & target_exists


def all_held(
    track_pos: Float[Array, "... n T 2"],
    track_ok: Bool[Array, "... n T"],
    target_pos: Float[Array, "... K 2"],
    target_exists: Bool[Array, "... K"],
    *,
    radius: float = HELD_RADIUS,
) -> Bool[Array, "..."]:
    """Whether every existing target is held (:func:`targets_held`)."""
    held = targets_held(track_pos, track_ok, target_pos, target_exists, radius=radius)
    return jnp.all(held | ~target_exists, axis=-1)
