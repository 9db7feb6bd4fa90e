"""Downward-looking camera with a square field of view and range-bearing noise.

Field of view: the axis-aligned square of side ``fov`` centred on the agent's position (the
paper's gimbal keeps the image aligned with the map axes).

Noise (the paper's eq. 3): for a sensor at ``s`` and a target at ``x``, with ``r = max(|x - s|,
r0)`` and ``rho`` the bearing from sensor to target,

    R = alpha * G(rho) diag(0.1 r, 0.1 pi r) G(rho)^T,

``G`` the rotation by ``rho``: the error grows linearly with range, and more across the line of
sight than along it. ``cos(rho), sin(rho)`` are taken from ``dx / d, dy / d`` (no ``atan2``); at
``d = 0`` the bearing is taken as 0 (the matrix is then ``alpha * 0.1 r0 diag(1, pi)``). The paper's
constants are :data:`RANGE_NOISE` (the 0.1) and :data:`CROSS_RANGE_RATIO` (the pi).

The entry-level closed forms live here once, elementwise and broadcastable, and serve both the
matrix code and the planner's fused Q kernel (``jaxmtt.planning.fused``, which calls them on
``[agents, tracks, batch]`` entry arrays): :func:`fov_entries` (the FoV test),
:func:`bearing_entries` (``cos, sin`` of the line of sight) and :func:`noise_inv_entries` (the
entries of ``R^-1``, in the two roundings the kernel uses; the reference Q-value builds its
``R^-1`` from them too, :func:`noise_inv`).

Measurements of a scan: every target that exists, lies in the FoV and is not occluded is
detected with probability ``p_d`` and measured as ``z = H x + v``, ``v ~ N(0, noise_scale * R)``;
optional clutter is Poisson with mean ``clutter_rate * fov^2`` (uniform in the FoV). The scan is a
fixed-size array of ``max_meas`` slots with a validity mask; the order of the slots is a random
permutation so that slot indices carry no target identity.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.types import Scan

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

#: The paper's 0.1 (eq. 3): the noise variance along the line of sight is ``alpha * 0.1 * r``.
RANGE_NOISE = 0.1

#: The paper's pi (eq. 3): the variance across the line of sight is pi times the one along it.
CROSS_RANGE_RATIO = jnp.pi

#: :func:`noise_inv_entries`' forms (the same ``R^-1``, two roundings).
NOISE_INV_FORMS = ("bearing", "difference")


class CameraParams(NamedTuple):
    """Per-agent camera parameters as arrays (stack them over agents to vmap).

    Attributes:
        fov: Side of the square field of view (m).
        alpha: Sensing-quality factor multiplying the noise covariance.
        r0: Minimal effective range (m) in the noise model.
    """

    fov: Float[Array, ""]
    alpha: Float[Array, ""]
    r0: Float[Array, ""]


def in_fov(
    sensor_pos: Float[Array, "2"], target_pos: Float[Array, "... 2"], fov: Float[Array, ""]
) -> Bool[Array, "..."]:
    """Whether target positions lie in the square FoV (boundary included)."""
    d = target_pos - sensor_pos
    return fov_entries(d[..., 0], d[..., 1], fov)


def fov_entries(
    dx: Float[Array, "..."], dy: Float[Array, "..."], fov: Float[Array, "..."]
) -> Bool[Array, "..."]:
    """The FoV test on the offsets ``(dx, dy) = target - sensor`` (broadcasting).

    The one formula of :func:`in_fov`, also called by the fused Q kernel
    (``jaxmtt.planning.fused``) on its entry arrays.
    """
    half = 0.5 * fov
    return (jnp.abs(dx) <= half) & (jnp.abs(dy) <= half)


def bearing_entries(
    dx: Float[Array, "..."], dy: Float[Array, "..."], dist: Float[Array, "..."]
) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """``cos(rho), sin(rho)`` of the line of sight ``(dx, dy)`` of length ``dist`` (broadcasting).

    ``dx / d, dy / d``, and bearing 0 (``(1, 0)``) at ``d = 0``: the rotation ``G`` of
    :func:`noise_cov` and of the fused Q kernel's ``R^-1`` (:func:`noise_inv_entries`).
    """
    safe = jnp.where(dist > 0, dist, 1.0)
    c = jnp.where(dist > 0, dx / safe, 1.0)
    s = jnp.where(dist > 0, dy / safe, 0.0)
    return c, s


def noise_cov(
    sensor_pos: Float[Array, "2"],
    target_pos: Float[Array, "2"],
    alpha: Float[Array, ""],
    r0: Float[Array, ""],
) -> Float[Array, "2 2"]:
    """The paper's range-bearing measurement covariance ``R(s, x)`` (see module docstring)."""
    d = target_pos - sensor_pos
    dist = jnp.sqrt(jnp.sum(d * d))
    r = jnp.maximum(dist, r0)
    c, s = bearing_entries(d[0], d[1], dist)
    a = RANGE_NOISE * r  # along the line of sight
    b = RANGE_NOISE * CROSS_RANGE_RATIO * r  # across it
    r00 = a * c * c + b * s * s
    r11 = a * s * s + b * c * c
    r01 = (a - b) * c * s
    return alpha * jnp.array([[r00, r01], [r01, r11]])


def noise_inv_entries(
    dx: Float[Array, "..."],
    dy: Float[Array, "..."],
    alpha: Float[Array, "..."],
    r0: Float[Array, "..."],
    *,
    seen: Bool[Array, "..."] | None = None,
    weight: float = 1.0,
    form: str = "bearing",
) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """The entries ``(00, 01, 11)`` of ``weight * R^-1`` at the offsets ``(dx, dy)`` (broadcasting).

    ``R^-1 = G diag(1/a, 1/b) G^T / alpha`` with ``a = 0.1 r``, ``b = pi a`` (:func:`noise_cov`):
    with ``ia = 1 / (alpha a)`` and ``ib = 1 / (alpha b)`` the entries are ``c^2 ia + s^2 ib``,
    ``c s (ia - ib)`` and ``s^2 ia + c^2 ib``. Two roundings of this one formula, both used by
    the fused Q kernel (``jaxmtt.planning.fused``), whose float32 bits the published results
    depend on (so they are not merged):

    * ``"bearing"``: ``c, s`` from :func:`bearing_entries`, ``ia``, ``ib`` as written, times
      ``w = where(seen, weight, 0)`` (the off-diagonal as ``((w c) s) (ia - ib)``) when a mask
      or weight is given (the kernel's per-agent path; unmasked: the reference Q-value,
      through :func:`noise_inv`);
    * ``"difference"``: ``c^2 = dx^2 / d^2``, ``cs = dx dy / d^2`` and ``delta = ia - ib = ia (1 -
      1/pi)``: ``ib + c^2 delta``, ``cs delta``, ``ia - c^2 delta``, with ``ia = weight / (alpha
      a)`` zeroed where not seen before the entries are formed (the kernel's shared path).

    Args:
        dx: Target minus sensor, x.
        dy: Target minus sensor, y.
        alpha: The camera's sensing-quality factor.
        r0: The camera's minimal effective range.
        seen: Where the sighting counts (the others give 0); None: everywhere.
        weight: A factor of every entry (the shared path's consensus ``1/n``).
        form: ``"bearing"`` or ``"difference"`` (see above).

    Returns:
        The three distinct entries of the symmetric ``weight * R^-1``.

    Raises:
        ValueError: If ``form`` is not one of :data:`NOISE_INV_FORMS`.
    """
    if form == "bearing":
        d = jnp.sqrt(dx * dx + dy * dy)
        r = jnp.maximum(d, r0)
        c, s = bearing_entries(dx, dy, d)
        ia = 1.0 / (alpha * RANGE_NOISE * r)
        ib = 1.0 / (alpha * RANGE_NOISE * CROSS_RANGE_RATIO * r)
        if seen is None and weight == 1.0:
            return c * c * ia + s * s * ib, c * s * (ia - ib), s * s * ia + c * c * ib
        w = weight if seen is None else jnp.where(seen, weight, 0.0)
        # the kernel's order: w (c^2 ia + s^2 ib), (w c) s (ia - ib), w (s^2 ia + c^2 ib)
        return w * (c * c * ia + s * s * ib), w * c * s * (ia - ib), w * (s * s * ia + c * c * ib)
    if form != "difference":
        raise ValueError(f"form = {form!r} is not allowed: choose one of {list(NOISE_INV_FORMS)}")
    d2 = dx * dx + dy * dy
    pos = d2 > 0
    inv_d2 = 1.0 / jnp.where(pos, d2, 1.0)
    c2 = jnp.where(pos, dx * dx * inv_d2, 1.0)
    cs = dx * dy * inv_d2
    r = jnp.maximum(jnp.sqrt(d2), r0)
    ia = weight / (alpha * RANGE_NOISE * r)  # the along-range entry of R^-1, weighted
    if seen is not None:
        ia = jnp.where(seen, ia, 0.0)
    delta = ia * (1.0 - 1.0 / CROSS_RANGE_RATIO)  # ia - ib
    return ia - delta + c2 * delta, cs * delta, ia - c2 * delta


def noise_inv(
    sensor_pos: Float[Array, "2"],
    target_pos: Float[Array, "2"],
    alpha: Float[Array, ""],
    r0: Float[Array, ""],
) -> Float[Array, "2 2"]:
    """``R(s, x)^-1`` as a matrix, from :func:`noise_inv_entries` (``"bearing"`` form)."""
    d = target_pos - sensor_pos
    i00, i01, i11 = noise_inv_entries(d[0], d[1], alpha, r0)
    return jnp.stack([jnp.stack([i00, i01]), jnp.stack([i01, i11])])


def noise_cov_batch(
    sensor_pos: Float[Array, "2"], target_pos: Float[Array, "K 2"], cam: CameraParams
) -> Float[Array, "K 2 2"]:
    """``noise_cov`` for many targets seen by one camera."""
    return jax.vmap(noise_cov, in_axes=(None, 0, None, None))(
        sensor_pos, target_pos, cam.alpha, cam.r0
    )


def measure(
    key: Array,
    sensor_pos: Float[Array, "2"],
    target_pos: Float[Array, "K 2"],
    observable: Bool[Array, " K"],
    cam: CameraParams,
    *,
    p_d: float | Float[Array, ""],
    max_meas: int,
    noise_scale: float = 1.0,
    clutter_rate: float = 0.0,
    pack: bool = False,
) -> tuple[Scan, Bool[Array, " M"], Float[Array, " M"]]:
    """Simulate one camera scan.

    Args:
        key: PRNG key.
        sensor_pos: Camera position.
        target_pos: True target positions.
        observable: Targets that exist and are not occluded (the FoV test is done here).
        cam: Camera parameters.
        p_d: Detection probability of an observable target in the FoV.
        max_meas: Number of measurement slots (static; must be >= K when clutter is used, or
            detections beyond the capacity are dropped).
        noise_scale: Scale of the simulated noise covariance relative to ``R`` (1 = the
            tracker's model; the authors' code used 0.5).
        clutter_rate: Expected false alarms per square metre of FoV (0 = none, the paper); a
            Python number or a 0-d array.
        pack: ``tracker.meas_overflow = "drop"`` (static): the detections (targets and up to
            ``max_meas`` false alarms) are packed into the ``max_meas`` slots; when there are
            more, a uniformly random subset of them is kept (so no target is favoured by its
            index), so ``max_meas`` may be smaller than ``K``. When they fit, the scan is the
            unpacked one. ``False``: slot ``k`` belongs to target ``k`` (``max_meas >= K``).

    Returns:
        ``(scan, from_target, source)``: the padded scan, which slots hold target-originated
        measurements, and the index of the originating target (``-1`` for clutter/padding).
    """
    k = target_pos.shape[0]
    k_det, k_noise, k_nc, k_cl, k_perm = jax.random.split(key, 5)
    seen = observable & in_fov(sensor_pos, target_pos, cam.fov)
    detected = seen & (jax.random.uniform(k_det, (k,)) < p_d)
    R = noise_cov_batch(sensor_pos, target_pos, cam)
    chol = jnp.linalg.cholesky(noise_scale * R)
    eps = jax.random.normal(k_noise, (k, 2), dtype=target_pos.dtype)
    z_t = target_pos + jnp.einsum("kij,kj->ki", chol, eps)

    n_cl_slots = max_meas if pack else max(max_meas - k, 0)
    # A Python 0 draws no clutter at all; an array (a scenario's number passed as data,
    # jaxmtt.numbers, kept static when 0) may be any rate >= 0.
    no_clutter = isinstance(clutter_rate, int | float) and clutter_rate <= 0
    if not no_clutter and n_cl_slots > 0:
        lam = clutter_rate * cam.fov**2
        n_cl = jnp.minimum(jax.random.poisson(k_nc, lam), n_cl_slots)
        u = jax.random.uniform(k_cl, (n_cl_slots, 2), dtype=target_pos.dtype) - 0.5
        z_c = sensor_pos + u * cam.fov
        valid_c = jnp.arange(n_cl_slots) < n_cl
    else:
        z_c = jnp.zeros((n_cl_slots, 2), target_pos.dtype)
        valid_c = jnp.zeros((n_cl_slots,), bool)

    z = jnp.concatenate([z_t, z_c], axis=0)
    valid = jnp.concatenate([detected, valid_c], axis=0)
    source = jnp.concatenate([jnp.arange(k), -jnp.ones(n_cl_slots, int)])
    if pack:  # a random max_meas of the detections (all when they fit), kept in slot order
        u = jax.random.uniform(jax.random.fold_in(k_perm, 1), valid.shape)
        keep = jnp.sort(jnp.argsort(jnp.where(valid, u, 2.0))[:max_meas])
        z, valid, source = z[keep], valid[keep], source[keep]
    z, valid, source = z[:max_meas], valid[:max_meas], source[:max_meas]
    if z.shape[0] < max_meas:  # pad
        pad = max_meas - z.shape[0]
        z = jnp.concatenate([z, jnp.zeros((pad, 2), z.dtype)])
        valid = jnp.concatenate([valid, jnp.zeros((pad,), bool)])
        source = jnp.concatenate([source, -jnp.ones(pad, int)])
    perm = jax.random.permutation(k_perm, max_meas)
    z, valid, source = z[perm], valid[perm], source[perm]
    z = jnp.where(valid[:, None], z, 0.0)
    from_target = valid & (source >= 0)
    source = jnp.where(from_target, source, -1)
    return Scan(z=z, valid=valid), from_target, source
