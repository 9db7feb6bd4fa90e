"""One scan of one agent's tracker: predict, gate, JPDA, update, manage, initiate.

This is the closed loop's tracker. The planner's ``tracker`` fidelity imagines the scans with its
own fixed-shape tracker built on the same formulas (:mod:`jaxmtt.planning.imagined`: no births,
deletions or auction inside the rollout).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.filters import jpda
from jaxmtt.filters.kalman import innovation, predict
from jaxmtt.models.motion import H_POS
from jaxmtt.sensors.camera import CameraParams, noise_cov_batch
from jaxmtt.tracks.management import birth, confirm_and_delete, record_scan
from jaxmtt.types import EMPTY, Scan, TrackTable
from jaxmtt.world.occlusion import OcclusionMap, occluded_batch

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

    from jaxmtt.config import TrackerConfig


#: Rows of LBP's sweeps when no more tracks gate a measurement (``jpda.marginals_lbp``'s
#: ``max_rows``; the beliefs of every row, up to float32 rounding). A scan of the ``swarm`` (16
#: measurement slots, 96 track slots) has at most 3 such tracks (base policy, trial 0).
LBP_ROWS = 16


class ScanDiagnostics(NamedTuple):
    """What one tracker step saw (for tests and plots).

    Attributes:
        beta: Association probabilities ``[T, M + 1]`` (column 0 = missed).
        counted: Which tracks counted this scan (observable or detected).
        detected: Which tracks counted a detection.
        unclaimed: Which measurements started new tracks (or would have, if slots were free).
    """

    beta: Float[Array, "T M1"]
    counted: Bool[Array, " T"]
    detected: Bool[Array, " T"]
    unclaimed: Bool[Array, " M"]


def coasting_mask(table: TrackTable, cfg: TrackerConfig) -> Bool[Array, " T"]:
    """Which tracks are *coasting*: occupied, with position-covariance trace above ``coast_trace``.

    A coasting track is one that no measurement has updated for a while (its target is hidden,
    out of view, or lost): the prediction alone has let its uncertainty grow.
    """
    pos_trace = table.cov[:, 0, 0] + table.cov[:, 1, 1]
    return (table.status != EMPTY) & (pos_trace > cfg.coast_trace)


def priority_gating(gated: Bool[Array, "T M"], yielding: Bool[Array, " T"]) -> Bool[Array, "T M"]:
    """Yielding tracks may only take measurements that no other (non-yielding) track gates.

    The tracker makes a track *yield* when the camera is not expected to see its target (its
    predicted position is hidden or outside the view, :func:`expected_in_view`) or when it is
    coasting (:func:`coasting_mask`). Without the rule JPDA gives such a track a share of the
    measurements of a nearby, well-tracked target whenever they fall in its gate (wide, as its
    covariance is large), and within a few scans it is pulled onto that target (track
    coalescence): the hidden target is then lost for good and the table holds a duplicate. With
    the rule a yielding track is re-acquired by a measurement that falls in its gate and in no
    other track's gate (its target reappearing), and it keeps its label.
    """
    claimed = jnp.any(gated & ~yielding[:, None], axis=0)
    return gated & ~(yielding[:, None] & claimed[None, :])


def expected_in_view(
    sensor_pos: Float[Array, "2"],
    pred_pos: Float[Array, "T 2"],
    pred_cov: Float[Array, "T 4 4"],
    fov: Float[Array, ""],
    count_sigma: float,
) -> Bool[Array, " T"]:
    """Whether the camera is expected to see each track: the counting rule's FoV test.

    True when the predicted position, widened by ``count_sigma`` standard deviations per axis
    (``sqrt(P_xx)``, ``sqrt(P_yy)``), lies inside the square FoV. With ``count_sigma = 0`` this is
    the plain test of the predicted position; with 1 (the default) a track whose position is
    uncertain on the scale of the FoV (a coasting track) is not expected to be seen, so a scan
    that misses it is no evidence that the target is gone.
    """
    d = jnp.abs(pred_pos - sensor_pos)
    sig = jnp.sqrt(jnp.maximum(jnp.stack([pred_cov[:, 0, 0], pred_cov[:, 1, 1]], axis=-1), 0.0))
    half = 0.5 * fov
    reach = d + count_sigma * sig
    return (reach[:, 0] <= half) & (reach[:, 1] <= half)


def tracker_step(
    table: TrackTable,
    next_label: Int[Array, ""],
    scan: Scan,
    sensor_pos: Float[Array, "2"],
    cam: CameraParams,
    occ: OcclusionMap,
    F: Float[Array, "4 4"],
    Q: Float[Array, "4 4"],
    *,
    agent_id: int | Int[Array, ""],
    n_agents: int,
    cfg: TrackerConfig,
) -> tuple[TrackTable, Int[Array, ""], ScanDiagnostics]:
    """Advance one agent's track table by one sensing step.

    Steps: Kalman prediction of every occupied slot; ``R`` per track at its predicted position;
    chi-square gating, with :func:`priority_gating` of coasting and hidden tracks
    (``cfg.priority_gating``); JPDA association probabilities (``cfg.association``); JPDA update;
    detection history of the counted scans; confirmation and deletion; birth from measurements
    in no track's gate.

    Args:
        table: The agent's track table.
        next_label: The agent's label counter.
        scan: This step's measurements.
        sensor_pos: Camera position at the scan.
        cam: Camera parameters.
        occ: Occlusion map (tracks predicted inside it are not expected to be seen).
        F: Target transition matrix over one sensing step.
        Q: Target process-noise covariance over one sensing step.
        agent_id: Index of the agent.
        n_agents: Number of agents (labels).
        cfg: Tracker configuration (static).

    Returns:
        ``(table, next_label, diagnostics)``.
    """
    dtype = table.mean.dtype
    F = jnp.asarray(F, dtype)
    Q = jnp.asarray(Q, dtype)
    H = jnp.asarray(H_POS, dtype)
    occupied = table.status != EMPTY

    mean, cov = jax.vmap(predict, in_axes=(0, 0, None, None))(table.mean, table.cov, F, Q)
    mean = jnp.where(occupied[:, None], mean, table.mean)
    cov = jnp.where(occupied[:, None, None], cov, table.cov)

    pred_pos = mean[:, :2]
    R = noise_cov_batch(sensor_pos, pred_pos, cam)
    z_pred, S = jax.vmap(innovation, in_axes=(0, 0, None, 0))(mean, cov, H, R)
    observable = expected_in_view(sensor_pos, pred_pos, cov, cam.fov, cfg.count_sigma) & ~(
        occluded_batch(occ, pred_pos)
    )
    threshold = jpda.gate_threshold(cfg.p_g)
    gated, log_lik = jpda.gate(z_pred, S, scan.z, occupied, scan.valid, threshold)
    if cfg.priority_gating:
        yielding = (coasting_mask(table._replace(cov=cov), cfg) | ~observable) & occupied
        gated = priority_gating(gated, yielding)
    beta = jpda.association_probabilities(
        log_lik,
        gated,
        occupied,
        p_d=cfg.p_d,
        p_g=cfg.p_g,
        clutter_density=cfg.clutter_density,
        method=cfg.association,
        lbp_iterations=cfg.lbp_iterations,
        lbp_rows=LBP_ROWS,
    )
    upd_mean, upd_cov = jax.vmap(jpda.jpda_update, in_axes=(0, 0, None, 0, 0, None))(
        mean, cov, scan.z, beta, R, H
    )
    mean = jnp.where(occupied[:, None], upd_mean, mean)
    cov = jnp.where(occupied[:, None, None], upd_cov, cov)
    table = table._replace(mean=mean, cov=cov)

    detected = occupied & (1.0 - beta[:, 0] >= cfg.hit_threshold)
    counted = occupied & (observable | detected)
    table = record_scan(table, counted, detected)
    table = confirm_and_delete(table, cfg)

    unclaimed = scan.valid & ~jnp.any(gated, axis=0)
    R_meas = noise_cov_batch(sensor_pos, scan.z, cam)
    table, next_label = birth(
        table, next_label, scan.z, R_meas, unclaimed, agent_id=agent_id, n_agents=n_agents, cfg=cfg
    )
    return table, next_label, ScanDiagnostics(beta, counted, detected, unclaimed)
