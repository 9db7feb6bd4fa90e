"""Track management: M-of-N confirmation and deletion, covariance deletion, birth.

Stone Soup vocabulary: the *initiator* is :func:`birth`, the *deleter* is
:func:`confirm_and_delete`.

Counting rule (the one thing the paper leaves open). A scan *counts* for a track only when the
sensor could have seen the target: the track's predicted position lies inside the agent's field
of view and outside every occluding region, or the track was detected anyway (a measurement
associated with it, e.g. at the edge of the FoV). Uncounted scans leave the track's detection
history untouched, so a target that walks out of view, or under a tree, is never declared dead
by the miss rule from scans in which it could not have been seen. Such a track is kept alive by
prediction until its position covariance grows past ``max_pos_cov_trace`` (or a neighbour keeps
it up to date through consensus).

* Confirmation: a TENTATIVE track with at least ``confirm_m`` detections among its last
  ``confirm_n`` counted scans becomes CONFIRMED (default 2 of 3).
* Tentative deletion: a TENTATIVE track that has had ``confirm_n`` counted scans without being
  confirmed is deleted (it failed its confirmation test).
* Miss deletion: a CONFIRMED track with at least ``delete_m`` misses among its last ``delete_n``
  counted scans is deleted (default 5 of 5).
* Covariance deletion: any track whose position-covariance trace exceeds ``max_pos_cov_trace``.
* Birth: every valid measurement that falls in no existing track's gate starts a TENTATIVE track
  in the first EMPTY slot (dropped if the table is full), with mean ``(z, 0, 0)`` and covariance
  ``blockdiag(R(z), birth_vel_std^2 I_2)``: the position is known to the measurement noise
  ``R`` evaluated at the measurement, the velocity is unknown, with a standard deviation of
  the order of a pedestrian's speed (3 m/s by default). The history starts with one detection.
* Labels: ``label = counter * n_agents + agent_id``, with a per-agent counter, so labels are
  unique across the fleet and never reused.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxmtt.types import CONFIRMED, EMPTY, TENTATIVE, TrackTable

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

    from jaxmtt.config import TrackerConfig


def empty_table(max_tracks: int, window: int, dtype=jnp.float32) -> TrackTable:
    """A table with every slot EMPTY (means 0, covariances identity, labels -1)."""
    return TrackTable(
        mean=jnp.zeros((max_tracks, 4), dtype),
        cov=jnp.broadcast_to(jnp.eye(4, dtype=dtype), (max_tracks, 4, 4)),
        status=jnp.zeros((max_tracks,), jnp.int32),
        history=jnp.zeros((max_tracks, window), bool),
        n_counted=jnp.zeros((max_tracks,), jnp.int32),
        label=-jnp.ones((max_tracks,), jnp.int32),
    )


def clear_slots(table: TrackTable, kill: Bool[Array, " T"]) -> TrackTable:
    """Reset the slots in ``kill`` to EMPTY (finite filler values)."""
    eye = jnp.eye(4, dtype=table.cov.dtype)
    return TrackTable(
        mean=jnp.where(kill[:, None], 0.0, table.mean),
        cov=jnp.where(kill[:, None, None], eye, table.cov),
        status=jnp.where(kill, EMPTY, table.status),
        history=jnp.where(kill[:, None], False, table.history),
        n_counted=jnp.where(kill, 0, table.n_counted),
        label=jnp.where(kill, -1, table.label),
    )


def record_scan(
    table: TrackTable, counted: Bool[Array, " T"], detected: Bool[Array, " T"]
) -> TrackTable:
    """Push this scan's outcome into the history of every track for which it counts."""
    shifted = jnp.concatenate([detected[:, None], table.history[:, :-1]], axis=1)
    window = table.history.shape[1]
    return table._replace(
        history=jnp.where(counted[:, None], shifted, table.history),
        n_counted=jnp.where(counted, jnp.minimum(table.n_counted + 1, window), table.n_counted),
    )


def _recent(table: TrackTable, n: int) -> Bool[Array, "T n"]:
    """Mask of the valid entries among the last ``n`` counted scans."""
    return jnp.arange(n)[None, :] < table.n_counted[:, None]


def confirm_and_delete(table: TrackTable, cfg: TrackerConfig) -> TrackTable:
    """Apply the M-of-N confirmation and the deletion rules (module docstring)."""
    occupied = table.status != EMPTY
    tentative = table.status == TENTATIVE
    hits_c = jnp.sum(table.history[:, : cfg.confirm_n] & _recent(table, cfg.confirm_n), axis=1)
    misses_d = jnp.sum(~table.history[:, : cfg.delete_n] & _recent(table, cfg.delete_n), axis=1)
    confirm = tentative & (hits_c >= cfg.confirm_m)
    status = jnp.where(confirm, CONFIRMED, table.status)
    table = table._replace(status=status)
    failed_tentative = (status == TENTATIVE) & (table.n_counted >= cfg.confirm_n)
    missed = (status == CONFIRMED) & (misses_d >= cfg.delete_m)
    if cfg.confirmed_deletion == "never":
        missed = jnp.zeros_like(missed)
    pos_trace = table.cov[:, 0, 0] + table.cov[:, 1, 1]
    too_uncertain = occupied & ~(pos_trace <= cfg.max_pos_cov_trace)  # also catches NaN
    return clear_slots(table, occupied & (failed_tentative | missed | too_uncertain))


def birth(
    table: TrackTable,
    next_label: Int[Array, ""],
    z: Float[Array, "M 2"],
    R: Float[Array, "M 2 2"],
    unclaimed: Bool[Array, " M"],
    *,
    agent_id: int | Int[Array, ""],
    n_agents: int,
    cfg: TrackerConfig,
) -> tuple[TrackTable, Int[Array, ""]]:
    """Start a TENTATIVE track for each unclaimed measurement (first EMPTY slot each).

    Args:
        table: Track table after deletion.
        next_label: This agent's label counter.
        z: Measurements.
        R: The tracker's noise covariance evaluated at each measurement.
        unclaimed: Valid measurements in no track's gate.
        agent_id: Index of the agent (for fleet-unique labels).
        n_agents: Number of agents.
        cfg: Tracker configuration.

    Returns:
        The table with the new tracks and the advanced label counter.
    """
    dtype = table.mean.dtype
    if cfg.birth_cov is not None:
        fixed = jnp.asarray(cfg.birth_cov, dtype)
    window = table.history.shape[1]
    first_hist = jnp.zeros((window,), bool).at[0].set(True)

    def one(carry, inputs):
        tab, lab = carry
        zj, Rj, new = inputs
        free = tab.status == EMPTY
        slot = jnp.argmax(free)
        do = new & free[slot]
        if cfg.birth_cov is not None:
            P0 = fixed
        else:
            P0 = jnp.zeros((4, 4), dtype)
            P0 = (
                P0.at[:2, :2].set(Rj).at[2:, 2:].set(cfg.birth_vel_std**2 * jnp.eye(2, dtype=dtype))
            )
        m0 = jnp.concatenate([zj, jnp.zeros((2,), dtype)])

        def put(arr, val):
            return arr.at[slot].set(jnp.where(do, val, arr[slot]))

        tab = TrackTable(
            mean=put(tab.mean, m0),
            cov=put(tab.cov, P0),
            status=put(tab.status, TENTATIVE),
            history=put(tab.history, first_hist),
            n_counted=put(tab.n_counted, 1),
            label=put(tab.label, (lab * n_agents + agent_id).astype(jnp.int32)),
        )
        return (tab, lab + do.astype(lab.dtype)), None

    (table, next_label), _ = jax.lax.scan(one, (table, next_label), (z, R, unclaimed))
    return table, next_label


def active_slots(status: Int[Array, "n T"], k: int) -> Int[Array, "n k"]:
    """Per row, ``k`` slots in increasing order: every occupied slot, then the first EMPTY ones.

    The selection of a table that a step can work on instead of the whole table when at most
    ``k`` slots are occupied: the occupied slots, and the EMPTY slots that a birth or an
    adoption would fill first (the first EMPTY slots, in slot order). Rows with more than
    ``k`` occupied slots get their first ``k`` occupied slots (the caller does not use them).

    Args:
        status: Slot status, shape ``[n, T]`` (one row per agent).
        k: Slots to select, ``1 <= k <= T`` (static).

    Returns:
        Slot indices ``[n, k]``, increasing along each row.
    """
    occupied = status != EMPTY
    n_occ = jnp.sum(occupied, axis=-1, keepdims=True)
    rank_empty = jnp.cumsum(~occupied, axis=-1) - 1
    chosen = occupied | (rank_empty < k - n_occ)
    return jnp.argsort(~chosen, axis=-1, stable=True)[:, :k].astype(jnp.int32)


def gather_slots(tables: TrackTable, index: Int[Array, "n k"]) -> TrackTable:
    """The slots ``index`` of stacked tables (leading axes ``[n, T]``): tables of ``k`` slots."""

    def take(a):
        ix = index.reshape(index.shape + (1,) * (a.ndim - 2))
        return jnp.take_along_axis(a, ix, axis=1)

    return jax.tree.map(take, tables)


def scatter_slots(tables: TrackTable, index: Int[Array, "n k"], part: TrackTable) -> TrackTable:
    """``tables`` with the slots ``index`` set to ``part`` (inverse of :func:`gather_slots`)."""
    rows = jnp.arange(index.shape[0])[:, None]
    return jax.tree.map(lambda a, p: a.at[rows, index].set(p), tables, part)
