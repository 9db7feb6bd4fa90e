"""The imagined tracker: JPDA, misses and clutter inside the rollout (``fidelity = "tracker"``).

The ``information`` fidelity imagines every sighting as a perfectly associated measurement (the
paper, section III): with a linear-Gaussian model the covariance then does not depend on the
measurements (the separation principle). The ``tracker`` fidelity imagines what a tracker would
make of the scans: every imagined camera takes a scan of the sampled targets -- each target in
its view and not occluded is detected with probability ``p_d`` and measured with noise, plus
false alarms uniform in the view -- and every agent's tracks are updated by JPDA, the
association probabilities by loopy belief propagation with a fixed number of sweeps
(``planner.rollout_lbp_iterations``) or exactly (``planner.rollout_association = "exact"``).

Built for the imagination, not a copy of the closed loop's tracker (``jaxmtt.tracks``):

* the imagined track set is the planning belief's: track ``t`` follows sampled target ``t``
  (label = slot); no births, confirmations or deletions within the horizon, so the shapes are
  fixed;
* the imagined consensus associates tracks by label: it mixes slot ``t`` with slot ``t`` (the
  ``information`` fidelity's mixing, ``W^L`` on the imagined proximity graph);
* a track's measurement noise ``R`` is the camera's at its own (sampled) target, as in the
  ``information`` fidelity (the closed loop, which does not know where its target is, takes it at
  the predicted position); with ``p_d = 1``, no clutter and no noise the update is the
  information fidelity's (up to the missed-detection weight ``1 - p_d p_g``);
* no ``while_loop``, no auction, no sort: every step is element-wise array code on the fused
  kernel's layout (entries ``[n, T, B]``, the batch ``B`` = candidates x samples trailing), so it
  runs inside :func:`jaxmtt.planning.fused.plan_values_fused`'s per-agent rollout, the one
  rollout every fidelity and every policy uses;
* the random numbers of a scan are drawn per sample (:func:`draw_scans`) and shared by every
  candidate of the population (common random numbers): two candidates that fly the same way see
  the same scans, and differences between candidates are not noise.

The gating, the association weights and the JPDA update are the closed loop's formulas
(:mod:`jaxmtt.filters.jpda`) written entry-wise: the chi-square gate of ``tracker.p_g``, the
weights ``w_t0 = 1 - p_d p_g`` and ``w_tj = p_d N(z_j; H x_t, S_t) / lambda`` with the tracker's
``p_d`` and ``clutter_density``, the priority gating of coasting and unexpected tracks
(``tracker.priority_gating``), and the moment-matched PDA update with the combined innovation.
Where the imagined scans' ``p_d``, noise and clutter rate come from is
``planner.rollout_scan``: ``"sim"`` (the simulated sensors: ``sim.p_d``, ``sim.noise_scale``,
``sim.clutter_rate``) or ``"tracker"`` (the tracker's model: ``tracker.p_d``, noise ``R``,
``tracker.clutter_density``). ``docs/planning.md``, "The tracker fidelity", has the maths.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.filters import jpda
from jaxmtt.sensors.camera import CROSS_RANGE_RATIO, RANGE_NOISE, bearing_entries, fov_entries
from jaxmtt.utils.linalg import (
    Sym2,
    Sym4,
    axis_sum,
    full2,
    gain_step,
    mul2,
    sym4_sub,
    sym_part2,
    transpose2,
)

if TYPE_CHECKING:
    from jaxtyping import Array

    from jaxmtt.config import Scenario

__all__ = [
    "ScanDraws",
    "ScanModel",
    "TrackUpdate",
    "associate_lbp",
    "draw_scans",
    "imagined_scan",
    "imagined_update",
    "jpda_update_entries",
    "scan_model",
]

_LOG_2PI = math.log(2.0 * math.pi)
#: Largest log likelihood ratio kept (``e^60 ~ 1e26``): LBP runs on the ratios themselves, whose
#: sums must stay finite in float32.
_MAX_LOG_RATIO = 60.0


class ScanDraws(NamedTuple):
    """The random numbers of the imagined scans: ``[K, n, ..., S]`` (step, agent, ..., sample).

    Attributes:
        det: Uniforms ``[K, n, T, S]``: target ``t`` is detected when ``det < p_d``.
        ex: Standard normals ``[K, n, T, S]``: its noise along the first Cholesky axis.
        ey: Standard normals ``[K, n, T, S]``: ... and the second.
        count: Uniforms ``[K, n, S]``: the number of false alarms (Poisson inverse CDF).
        cx: Uniforms ``[K, n, C, S]``: the false alarms' places across the view ...
        cy: Uniforms ``[K, n, C, S]``: ... and along it.
    """

    det: Array
    ex: Array
    ey: Array
    count: Array
    cx: Array
    cy: Array


class ScanModel(NamedTuple):
    """What the imagined cameras and the imagined tracker assume (numbers, or 0-d arrays).

    Attributes:
        p_d: Detection probability of the imagined scans.
        noise_scale: Their noise covariance relative to ``R``.
        clutter_rate: Their expected false alarms per square metre of view.
        clutter_slots: Largest number of false alarms per scan (static).
        tracker_p_d: The tracker's detection probability (association weights).
        p_g: The tracker's gate probability.
        clutter_density: The tracker's clutter density (association weights).
        priority_gating: ``tracker.priority_gating`` (static).
        count_sigma: ``tracker.count_sigma`` (which tracks are expected in view).
        coast_trace: ``tracker.coast_trace`` (which tracks are coasting).
        association: ``"lbp"`` or ``"exact"`` (static).
        iterations: LBP sweeps (static).
    """

    p_d: float | Array
    noise_scale: float | Array
    clutter_rate: float | Array
    clutter_slots: int
    tracker_p_d: float | Array
    p_g: float | Array
    clutter_density: float | Array
    priority_gating: bool
    count_sigma: float | Array
    coast_trace: float | Array
    association: str
    iterations: int


def _static_zero(x) -> bool:
    return isinstance(x, int | float) and x <= 0


def scan_model(scenario: Scenario) -> ScanModel:
    """The imagined scans and tracker of ``scenario`` (``planner.rollout_scan`` and friends).

    No false-alarm slots when the imagined clutter rate is a static 0 (a plain scenario with
    ``sim.clutter_rate = 0`` under ``rollout_scan = "sim"``).
    """
    pl, sim, tr = scenario.planner, scenario.sim, scenario.tracker
    if pl.rollout_scan == "sim":
        p_d, noise, rate = sim.p_d, sim.noise_scale, sim.clutter_rate
    else:
        p_d, noise, rate = tr.p_d, 1.0, tr.clutter_density
    slots = 0 if _static_zero(rate) else pl.rollout_clutter_slots
    return ScanModel(
        p_d=p_d,
        noise_scale=noise,
        clutter_rate=rate,
        clutter_slots=slots,
        tracker_p_d=tr.p_d,
        p_g=tr.p_g,
        clutter_density=tr.clutter_density,
        priority_gating=tr.priority_gating,
        count_sigma=tr.count_sigma,
        coast_trace=tr.coast_trace,
        association=pl.rollout_association,
        iterations=pl.rollout_lbp_iterations,
    )


def draw_scans(scan_keys: Array, steps: int, n: int, T: int, C: int, dtype) -> ScanDraws:
    """The random numbers of every imagined scan of every sample: one key per sample.

    The same key gives the same numbers for any population (common random numbers); a
    sample's numbers do not depend on the other samples'.
    """

    def one(key):
        k = jax.random.split(key, 6)
        u = lambda kk, shape: jax.random.uniform(kk, shape, dtype)  # noqa: E731
        g = lambda kk, shape: jax.random.normal(kk, shape, dtype)  # noqa: E731
        return ScanDraws(
            det=u(k[0], (steps, n, T)),
            ex=g(k[1], (steps, n, T)),
            ey=g(k[2], (steps, n, T)),
            count=u(k[3], (steps, n)),
            cx=u(k[4], (steps, n, C)),
            cy=u(k[5], (steps, n, C)),
        )

    draws = jax.vmap(one)(scan_keys)  # [S, K, n, ...]
    return jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), draws)


def _noise_cov_entries(dx, dy, alpha, r0) -> Sym2:
    """The entries of the camera's ``R`` at the offsets ``(dx, dy)`` (:func:`noise_cov`)."""
    d = jnp.sqrt(dx * dx + dy * dy)
    r = jnp.maximum(d, r0)
    c, s = bearing_entries(dx, dy, d)
    a = RANGE_NOISE * r
    b = RANGE_NOISE * CROSS_RANGE_RATIO * r
    return Sym2(
        alpha * (a * c * c + b * s * s), alpha * (a - b) * c * s, alpha * (a * s * s + b * c * c)
    )


def _false_alarm_count(u: Array, lam: Array, slots: int) -> Array:
    """``min(N, slots)`` with ``N ~ Poisson(lam)``, by the inverse CDF of the uniform ``u``."""
    pmf = jnp.exp(-lam)
    cdf = pmf
    count = jnp.zeros(u.shape, jnp.int32)
    for c in range(slots):
        count = count + (u > cdf).astype(jnp.int32)
        pmf = pmf * lam / (c + 1.0)
        cdf = cdf + pmf
    return count


def imagined_scan(yx, yy, vis, px, py, cams, draws: ScanDraws, model: ScanModel):
    """Every imagined camera's scan of the sampled targets: ``[n, M, B]`` with ``M = T + C``.

    Args:
        yx: Sampled target x ``[T, B]``.
        yy: Sampled target y ``[T, B]``.
        vis: Valid and not occluded ``[T, B]``.
        px: Agent x ``[n, B]``.
        py: Agent y ``[n, B]``.
        cams: The (rollout) cameras (fields ``[n]``).
        draws: This step's draws (:class:`ScanDraws` without the step axis, batch ``B``).
        model: The imagined scans (:func:`scan_model`).

    Returns:
        ``(zx, zy, valid, R)``: the measurements (slot ``t < T`` from target ``t``, the others
        false alarms) and every target's noise ``R`` at each camera (:class:`Sym2`, ``[n, T,
        B]``).
    """
    dx, dy = yx[None] - px[:, None], yy[None] - py[:, None]
    fov = cams.fov[:, None, None]
    seen = vis[None] & fov_entries(dx, dy, fov)
    det = seen & (draws.det < model.p_d)
    R = _noise_cov_entries(dx, dy, cams.alpha[:, None, None], cams.r0[:, None, None])
    # z = y + chol(noise_scale R) e
    l00 = jnp.sqrt(R.a)
    l10 = R.b / l00
    l11 = jnp.sqrt(jnp.maximum(R.d - l10 * l10, 0.0))
    sq = jnp.sqrt(jnp.asarray(model.noise_scale, yx.dtype))
    zx = yx[None] + sq * l00 * draws.ex
    zy = yy[None] + sq * (l10 * draws.ex + l11 * draws.ey)
    C = model.clutter_slots
    if C == 0:
        return zx, zy, det, R
    lam = model.clutter_rate * cams.fov * cams.fov  # [n]
    count = _false_alarm_count(draws.count, lam[:, None], C)  # [n, B]
    cvalid = jnp.arange(C)[None, :, None] < count[:, None, :]
    cx = px[:, None] + (draws.cx - 0.5) * fov
    cy = py[:, None] + (draws.cy - 0.5) * fov
    return (
        jnp.concatenate([zx, cx], axis=1),
        jnp.concatenate([zy, cy], axis=1),
        jnp.concatenate([det, cvalid], axis=1),
        R,
    )


def computed_once(mask: Array) -> Array:
    """``mask``, unchanged, but computed once for all its consumers (XLA CPU).

    XLA's fusion copies a cheap element-wise producer (compares, ands) into each of its
    consumers, and a consumer that broadcasts it reads each element many times: the priority
    gating's ``yielding [n, T, B]`` (occlusion tests of the predicted means) was recomputed for
    every measurement of the ``[n, T, M, B]`` gate and inside the reduce over the tracks, about a
    fifth of the tracker fidelity's Q-value. A square root is an op the fusion does not copy, so
    its input is computed once (``optimization_barrier`` is removed by XLA CPU's pipeline). The
    result is exact: ``sqrt(1) = 1 > 0.5``, ``sqrt(0) = 0``.
    """
    return jnp.sqrt(jnp.where(mask, 1.0, 0.0)) > 0.5


def associate_lbp(ratio: Array, iterations: int) -> tuple[Array, Array]:
    r"""JPDA marginals by loopy belief propagation on the likelihood ratios ``[n, T, M, B]``.

    :func:`jaxmtt.filters.jpda.marginals_lbp`'s sweeps (Williams & Lau 2014) on the ratios
    :math:`\ell_{tj} = w_{tj} / w_{t0}` (0 where not gated) instead of their logs:
    :math:`\mu_{tj} = \ell_{tj} / (1 + \sum_{j' \ne j} \ell_{tj'} \nu_{tj'})`,
    :math:`\nu_{tj} = 1 / (1 + \sum_{t' \ne t} \mu_{t'j})`, the leave-one-out sums as the
    total minus the own term (adds only). ``iterations = 0`` gives the independent per-track PDA.

    Returns:
        ``(beta0 [n, T, B], beta [n, T, M, B])``: missed and per-measurement probabilities.
    """

    def sweep(_, nu):
        # the sums over the middle axes as element-wise adds (axis_sum): XLA CPU's reduce over
        # a non-minor axis ran in scalar code here (0.6 against 0.4 ms per sweep)
        x = ratio * nu
        mu = ratio / (1.0 + jnp.maximum(axis_sum(x, 2)[:, :, None] - x, 0.0))
        return 1.0 / (1.0 + jnp.maximum(axis_sum(mu, 1)[:, None] - mu, 0.0))

    nu = jax.lax.fori_loop(0, iterations, sweep, jnp.ones_like(ratio))
    w = ratio * nu
    den = 1.0 + jnp.sum(w, axis=2)
    return 1.0 / den, w / den[:, :, None]


def _associate_exact(log_ratio: Array, gated: Array) -> tuple[Array, Array]:
    """Exact JPDA marginals (:func:`jaxmtt.filters.jpda.marginals_exact`) per agent and batch."""
    n, T, M, B = log_ratio.shape
    log_l = jnp.where(gated, log_ratio, jpda.NEG_INF)
    log_w = jnp.concatenate([jnp.zeros((n, T, 1, B), log_l.dtype), log_l], axis=2)
    flat = jnp.moveaxis(log_w, -1, 1).reshape(n * B, T, M + 1)
    beta = jax.vmap(jpda.marginals_exact)(flat).reshape(n, B, T, M + 1)
    beta = jnp.moveaxis(beta, 1, -1)
    return beta[:, :, 0], beta[:, :, 1:]


class TrackUpdate(NamedTuple):
    """One imagined scan's effect on every agent's tracks (entries ``[n, T, B]``).

    Attributes:
        cov: Updated covariances.
        mean: Updated means ``(x, y, vx, vy)``.
        beta0: Probability that each track was missed.
        gated: Number of measurements in each track's gate.
    """

    cov: Sym4
    mean: tuple[Array, Array, Array, Array]
    beta0: Array
    gated: Array


def jpda_update_entries(cov: Sym4, mean, R: Sym2, zx, zy, beta0, beta) -> tuple[Sym4, tuple]:
    r"""The PDA update of every track with the combined innovation (:func:`jpda.jpda_update`).

    With :math:`S = P_{pp} + R`, :math:`K = P H^T S^{-1}`, :math:`\nu_j = z_j - H x` and
    :math:`\bar\nu = \sum_j \beta_j \nu_j`: :math:`x^+ = x + K \bar\nu` and
    :math:`P^+ = P - K C K^T` with :math:`C = (1 - \beta_0) S - \Sigma`,
    :math:`\Sigma = \sum_j \beta_j (\nu_j - \bar\nu)(\nu_j - \bar\nu)^T + \beta_0 \bar\nu
    \bar\nu^T` (the spread of the mixture; the closed loop's centred form), computed as
    :math:`\sum_j \beta_j \nu_j \nu_j^T - \bar\nu \bar\nu^T` (equal, as
    :math:`\sum_j \beta_j = 1 - \beta_0`; one pass over the pairs, 5 % of the Q-value). Its
    float32 rounding error relative to :math:`P^+` is of order :math:`\epsilon d^2 P / R` for a
    decisive measurement at Mahalanobis distance :math:`d` (at most the gate's): about 8 % for a
    track re-found at ``P = 1000`` m^2 per axis with ``R = 0.02`` m^2 (after long coasting),
    negligible where ``P`` is near ``R``; the centred form's is several times smaller. ``P^+``
    stays positive definite; ``tests/test_imagined.py`` checks the bound and the sign. I.e.
    :math:`P^+ = P - P H^T D H P` with :math:`D = S^{-1} C S^{-1}`.

    ``cov``, ``mean``, ``R``: ``[n, T, B]``; ``zx``, ``zy``: ``[n, M, B]``; ``beta0 [n, T, B]``,
    ``beta [n, T, M, B]``.
    """
    S, _, r = _innovation_cov(cov, R)
    nx, ny = _innovations(zx, zy, mean)
    return _pda_update(cov, mean, S, r, nx, ny, beta0, beta)


def _innovation_cov(cov: Sym4, R: Sym2) -> tuple[Sym2, Array, Array]:
    """``S = P_pp + R`` of every track, its determinant and ``1 / det``."""
    pp = cov.pp
    S = Sym2(pp.a + R.a, pp.b + R.b, pp.d + R.d)
    det = S.a * S.d - S.b * S.b
    return S, det, 1.0 / det


def _innovations(zx, zy, mean) -> tuple[Array, Array]:
    """``z_j - x_t`` of every pair ``[n, T, M, B]`` (``zx [n, M, B]``, ``mean [n, T, B]``)."""
    return zx[:, None] - mean[0][:, :, None], zy[:, None] - mean[1][:, :, None]


def _pda_update(cov: Sym4, mean, S: Sym2, r, nx, ny, beta0, beta) -> tuple[Sym4, tuple]:
    """:func:`jpda_update_entries` on the tracks' ``S``, ``1 / det S`` and pair innovations."""
    pp = cov.pp
    Si = Sym2(S.d * r, -S.b * r, S.a * r)
    # Sigma = sum_j beta_j nu_j nu_j^T - nu_bar nu_bar^T (as sum_j beta_j = 1 - beta_0): the
    # five sums in one pass, none waiting for nu_bar
    bnx, bny = beta * nx, beta * ny
    bx, by = jnp.sum(bnx, axis=2), jnp.sum(bny, axis=2)
    sxx = jnp.sum(bnx * nx, axis=2) - bx * bx
    sxy = jnp.sum(bnx * ny, axis=2) - bx * by
    syy = jnp.sum(bny * ny, axis=2) - by * by
    w = 1.0 - beta0
    Cm = Sym2(w * S.a - sxx, w * S.b - sxy, w * S.d - syy)
    D = sym_part2(mul2(mul2(full2(Si), full2(Cm)), full2(Si)))
    Pp = full2(pp)
    Pv = cov.pv  # rows: position, columns: velocity
    Kp = mul2(Pp, full2(Si))  # P_pp S^-1
    Kv = mul2(transpose2(Pv), full2(Si))  # P_vp S^-1
    PD = mul2(Pp, full2(D))
    new_pp = sym_part2(mul2(PD, Pp))
    new_pv = mul2(PD, Pv)
    new_vv = sym_part2(mul2(mul2(transpose2(Pv), full2(D)), Pv))
    return sym4_sub(cov, new_pp, new_pv, new_vv), gain_step(mean, Kp, Kv, bx, by)


def imagined_update(
    cov: Sym4, mean, valid, px, py, cams, scan, model: ScanModel, visible_fn
) -> TrackUpdate:
    """One imagined scan of every agent: gate, associate and update its predicted tracks.

    Args:
        cov: Predicted covariances ``[n, T, B]``.
        mean: Predicted means ``(x, y, vx, vy)``, ``[n, T, B]``.
        valid: The belief's valid tracks ``[1, T, 1]``.
        px: Agent x ``[n, B]``.
        py: Agent y ``[n, B]``.
        cams: The (rollout) cameras.
        scan: :func:`imagined_scan`'s ``(zx, zy, zvalid, R)``.
        model: The imagined tracker (:func:`scan_model`).
        visible_fn: ``visible_fn(x, y)``: not occluded (element-wise), for the priority gating.

    Returns:
        The :class:`TrackUpdate`.
    """
    zx, zy, zvalid, R = scan
    pp = cov.pp
    S, det, r = _innovation_cov(cov, R)
    nx, ny = _innovations(zx, zy, mean)  # [n, T, M, B]
    ia, ib, idd = (e[:, :, None] * r[:, :, None] for e in (S.d, S.b, S.a))
    d2 = ia * nx * nx - 2.0 * ib * nx * ny + idd * ny * ny
    threshold = jpda.gate_threshold(model.p_g)
    gated = valid[:, :, None] & zvalid[:, None] & (d2 <= threshold)
    if model.priority_gating:
        sx, sy = jnp.sqrt(jnp.maximum(pp.a, 0.0)), jnp.sqrt(jnp.maximum(pp.d, 0.0))
        half = 0.5 * cams.fov[:, None, None]
        ox = jnp.abs(mean[0] - px[:, None]) + model.count_sigma * sx
        oy = jnp.abs(mean[1] - py[:, None]) + model.count_sigma * sy
        expected = (ox <= half) & (oy <= half) & visible_fn(mean[0], mean[1])
        yielding = computed_once((pp.a + pp.d > model.coast_trace) | ~expected)  # [n, T, B]
        claimed = jnp.any(gated & ~yielding[:, :, None], axis=1)  # [n, M, B]
        gated = gated & ~(yielding[:, :, None] & claimed[:, None])
    p_d, p_g = model.tracker_p_d, model.p_g
    # log of w_tj / w_t0 = p_d N(z_j; x_t, S_t) / (lambda (1 - p_d p_g)): a per-track constant
    # and -d2 / 2
    log_c = (
        jnp.log(jnp.asarray(p_d, zx.dtype))
        - jnp.log(jnp.asarray(model.clutter_density, zx.dtype))
        - jnp.log1p(-jnp.asarray(p_d * p_g, zx.dtype))
        - _LOG_2PI
        - 0.5 * jnp.log(det)
    )  # [n, T, B]
    if model.association == "exact":
        beta0, beta = _associate_exact(log_c[:, :, None] - 0.5 * d2, gated)
    else:
        c = jnp.exp(jnp.minimum(log_c, _MAX_LOG_RATIO))
        ratio = jnp.where(gated, c[:, :, None] * jnp.exp(-0.5 * d2), 0.0)
        beta0, beta = associate_lbp(ratio, model.iterations)
    cov, mean = _pda_update(cov, mean, S, r, nx, ny, beta0, beta)
    return TrackUpdate(cov, mean, beta0, jnp.sum(gated, axis=2))
