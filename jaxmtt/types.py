"""Pytree types shared by every layer of jaxmtt.

All states are ``NamedTuple`` pytrees of fixed-shape arrays so that they can be carried through
``jax.lax.scan``, ``jax.vmap`` and ``jax.jit`` unchanged. Capacities (number of track slots ``T``,
measurement slots ``M``) are static; occupancy is expressed by masks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

# Track status codes (stored as int32 in ``TrackTable.status``).
EMPTY = 0
TENTATIVE = 1
CONFIRMED = 2


class TrackTable(NamedTuple):
    """A fixed-capacity table of Gaussian tracks held by one agent.

    Attributes:
        mean: Track means ``(x, y, vx, vy)``, shape ``[T, 4]``.
        cov: Track covariances, shape ``[T, 4, 4]``.
        status: ``EMPTY``, ``TENTATIVE`` or ``CONFIRMED`` per slot, shape ``[T]``.
        history: Detection outcomes of the most recent *counted* scans, newest first, shape
            ``[T, W]`` (``True`` = detected). Only scans in which the track's predicted position was
            observable (inside the field of view and outside occlusion) are counted.
        n_counted: Number of valid entries in ``history`` (saturates at ``W``), shape ``[T]``.
        label: Stable, fleet-unique track label (``-1`` for empty slots), shape ``[T]``.
    """

    mean: Float[Array, "T 4"]
    cov: Float[Array, "T 4 4"]
    status: Int[Array, " T"]
    history: Bool[Array, "T W"]
    n_counted: Int[Array, " T"]
    label: Int[Array, " T"]


class Scan(NamedTuple):
    """One sensor scan: padded measurements with a validity mask.

    Attributes:
        z: Position measurements, shape ``[M, 2]`` (padding rows are zero).
        valid: Which rows are real measurements, shape ``[M]``.
    """

    z: Float[Array, "M 2"]
    valid: Bool[Array, " M"]


class AgentState(NamedTuple):
    """Kinematic state of a holonomic UAV: ``(x, y, theta, vx, vy)``.

    Attributes:
        pos: Position, shape ``[2]``.
        theta: Heading in radians (``atan2(vy, vx)``; unchanged while hovering), shape ``[]``.
        vel: Velocity, shape ``[2]``.
    """

    pos: Float[Array, "2"]
    theta: Float[Array, ""]
    vel: Float[Array, "2"]


class Truth(NamedTuple):
    """Ground-truth target trajectories sampled at the sensing rate.

    Attributes:
        pos: Positions, shape ``[S, K, 2]`` (``S`` sensing instants including ``t = 0``).
        vel: Velocities, shape ``[S, K, 2]``.
        exists: Whether target ``k`` is present at instant ``s``, shape ``[S, K]``.
    """

    pos: Float[Array, "S K 2"]
    vel: Float[Array, "S K 2"]
    exists: Bool[Array, "S K"]
