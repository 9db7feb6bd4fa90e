"""The undetected-target map: an intensity of the targets nobody has detected yet.

The Poisson "undetected" part of a PMBM filter (Boström-Rost, Axehill & Hendeby, "Sensor
management for search and track using the PMBM filter", IEEE TAES 2021) on a fixed grid: each
agent holds ``lambda[c]``, the expected number of targets in cell ``c`` that no track explains;
``sum_c lambda[c]`` is the expected number of undetected targets. Maths and choices:
``docs/search.md``.

* **Prediction** (:func:`predict_map`, every sensing step): diffusion, each cell giving the
  fraction ``a = D dt / w^2`` of its mass to each neighbour along an axis of cell width ``w``
  (a random walk of variance ``2 D dt`` per axis); at the map's borders the share that would
  leave stays in the cell (reflection), so the prediction keeps the mass exactly; then births,
  ``birth_rate * dt`` spread over the birth cells.
* **Look** (:func:`look_cells`, every camera scan): ``lambda <- (1 - p_d * seen) * lambda`` with
  ``seen`` the fraction of the cell inside the square field of view (closed form, the overlap of
  two axis-aligned squares) times the fraction of the cell not occluded (sampled once per
  trial, :func:`open_fraction`), i.e. the mass assumed uniform within a cell. Whatever is
  detected becomes tracks: the PMBM's undetected intensity after a look is ``(1 - p_D) lambda``
  whatever the scan holds, so a newly born track takes the mass it explains by this rule.
* **Lost tracks** (:func:`return_lost`): a deleted confirmed track puts one target back in the
  cell of its last estimate (``search.lost = "return"``).
* **Fusion** (:func:`fuse_maps`, with the tracks' consensus): cellwise minimum over the agent
  and its neighbours, or the consensus weights' average of ``log lambda``.

Every function is written for one agent's map (or, for the look, on entry arrays that
broadcast), lifted by ``jax.vmap`` at the call site. :func:`look_cells` is the one look rule
of the closed loop and of every rollout implementation (reference, fused kernel, NBO).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.consensus.graph import consensus_weights
from jaxmtt.types import CONFIRMED
from jaxmtt.world.occlusion import occluded_batch

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

    from jaxmtt.config import Scenario
    from jaxmtt.types import TrackTable
    from jaxmtt.world.occlusion import OcclusionMap

#: Sub-samples per cell axis of :func:`open_fraction` (16 points per cell).
OPEN_SUBSAMPLES = 4
#: Floor of ``lambda`` in the geometric fusion (``log 0`` is not a number).
LOG_FLOOR = 1e-30
#: Largest diffusion share per neighbour and step (the kernel ``[a, 1 - 2a, a]`` stays >= 0.5).
SPREAD_MAX = 0.25


class SearchGrid(NamedTuple):
    """The grid of the undetected-target map and its model numbers (arrays, traceable).

    The grid has ``Gy x Gx`` cells (static shape of ``open``); cell ``(j, i)`` covers
    ``x0 + [i, i + 1] wx`` by ``y0 + [j, j + 1] wy``.

    Attributes:
        x0: Map ``x_min``.
        y0: Map ``y_min``.
        wx: Cell width along x.
        wy: Cell width along y.
        open: Fraction of each cell not occluded ``[Gy, Gx]``.
        births: Share of the births in each cell ``[Gy, Gx]`` (sums to 1).
        birth_rate: Expected births per second.
        prior: Initial mass per cell (``prior_targets / cells``).
        ax: Diffusion share per x neighbour and sensing step.
        ay: Diffusion share per y neighbour and sensing step.
        p_d: Detection probability of a look (the tracker's ``p_d``).
    """

    x0: Float[Array, ""]
    y0: Float[Array, ""]
    wx: Float[Array, ""]
    wy: Float[Array, ""]
    open: Float[Array, "Gy Gx"]
    births: Float[Array, "Gy Gx"]
    birth_rate: Float[Array, ""]
    prior: Float[Array, ""]
    ax: Float[Array, ""]
    ay: Float[Array, ""]
    p_d: Float[Array, ""]


def cell_centres(grid: SearchGrid) -> tuple[Float[Array, " Gx"], Float[Array, " Gy"]]:
    """Cell centres along each axis: ``x0 + (i + 1/2) wx`` and ``y0 + (j + 1/2) wy``."""
    gy, gx = grid.open.shape
    dtype = grid.open.dtype
    cx = grid.x0 + (jnp.arange(gx, dtype=dtype) + 0.5) * grid.wx
    cy = grid.y0 + (jnp.arange(gy, dtype=dtype) + 0.5) * grid.wy
    return cx, cy


def open_fraction(
    occ: OcclusionMap, x0, y0, wx, wy, shape: tuple[int, int], dtype=jnp.float32
) -> Float[Array, "Gy Gx"]:
    """Fraction of each cell not occluded, from ``OPEN_SUBSAMPLES^2`` points per cell.

    The points are the centres of a regular ``k x k`` sub-grid of the cell (the occlusion test
    of the closed loop's cameras, :func:`jaxmtt.world.occlusion.occluded_batch`).
    """
    gy, gx = shape
    k = OPEN_SUBSAMPLES
    sub = (jnp.arange(gx * k, dtype=dtype) + 0.5) / k
    suby = (jnp.arange(gy * k, dtype=dtype) + 0.5) / k
    px = x0 + sub * wx
    py = y0 + suby * wy
    X, Y = jnp.meshgrid(px, py)  # [gy k, gx k]
    occluded = occluded_batch(occ, jnp.stack([X.ravel(), Y.ravel()], axis=-1))
    free = (~occluded).astype(dtype).reshape(gy, k, gx, k)
    return jnp.mean(free, axis=(1, 3))


def search_grid(scenario: Scenario, occ: OcclusionMap, dtype=jnp.float32) -> SearchGrid | None:
    """The map's grid for a scenario (``None`` without ``[search]`` cells).

    The numbers (map extent, ``dt``, ``D``, ``p_d``, ...) may be traced (:mod:`jaxmtt.numbers`);
    the cell counts are static.
    """
    sc = scenario.search
    if not sc.enabled:
        return None
    gx, gy = sc.cells_x, sc.cells_y
    (xa, xb), (ya, yb) = scenario.map.x_range, scenario.map.y_range
    x0, y0 = jnp.asarray(xa, dtype), jnp.asarray(ya, dtype)
    wx = (jnp.asarray(xb, dtype) - x0) / gx
    wy = (jnp.asarray(yb, dtype) - y0) / gy
    dt = jnp.asarray(scenario.sim.dt, dtype)
    D = jnp.asarray(sc.diffusion, dtype)
    if sc.births == "border":
        edge = jnp.zeros((gy, gx), bool)
        edge = edge.at[0, :].set(True).at[-1, :].set(True).at[:, 0].set(True).at[:, -1].set(True)
        births = edge.astype(dtype)
    else:
        births = jnp.ones((gy, gx), dtype)
    return SearchGrid(
        x0=x0,
        y0=y0,
        wx=wx,
        wy=wy,
        open=open_fraction(occ, x0, y0, wx, wy, (gy, gx), dtype),
        births=births / jnp.sum(births),
        birth_rate=jnp.asarray(sc.birth_rate, dtype),
        prior=jnp.asarray(prior_per_cell(scenario), dtype),
        ax=jnp.minimum(D * dt / (wx * wx), SPREAD_MAX),
        ay=jnp.minimum(D * dt / (wy * wy), SPREAD_MAX),
        p_d=jnp.asarray(scenario.tracker.p_d, dtype),
    )


def prior_per_cell(scenario: Scenario):
    """Every cell's mass at t = 0 (a number, possibly traced).

    ``search.prior_targets`` (unset: the scenario's number of targets) over the
    ``cells_x * cells_y`` cells.
    """
    sc = scenario.search
    prior = scenario.num_targets if sc.prior_targets is None else sc.prior_targets
    return prior / (sc.cells_x * sc.cells_y)


def _spread(m: Float[Array, "... L"], a: Float[Array, ""]) -> Float[Array, "... L"]:
    """Diffusion along the last axis, reflecting: ``[a, 1 - 2a, a]``, the border share kept."""
    if m.shape[-1] == 1:
        return m
    left = jnp.concatenate([m[..., :1], m[..., :-1]], axis=-1)  # m[i - 1], m[0] at the border
    right = jnp.concatenate([m[..., 1:], m[..., -1:]], axis=-1)  # m[i + 1], m[L-1] at the border
    return (1.0 - 2.0 * a) * m + a * (left + right)


def predict_map(mass: Float[Array, "Gy Gx"], grid: SearchGrid, dt) -> Float[Array, "Gy Gx"]:
    """One sensing step of prediction: diffusion (x, then y; mass kept) and births."""
    mass = _spread(mass, grid.ax)
    mass = _spread(mass.T, grid.ay).T
    return mass + grid.birth_rate * dt * grid.births


def view_fraction(
    dx: Float[Array, "..."],
    dy: Float[Array, "..."],
    wx: Float[Array, "..."],
    wy: Float[Array, "..."],
    fov: Float[Array, "..."],
) -> Float[Array, "..."]:
    """Fraction of a ``wx x wy`` cell inside a square FoV of side ``fov`` (broadcasting).

    ``(dx, dy)`` = cell centre minus camera position. The overlap of two axis-aligned
    intervals per axis: ``max(0, min(dx + wx/2, fov/2) - max(dx - wx/2, -fov/2)) / wx``.
    """
    h = 0.5 * fov
    ox = jnp.minimum(dx + 0.5 * wx, h) - jnp.maximum(dx - 0.5 * wx, -h)
    oy = jnp.minimum(dy + 0.5 * wy, h) - jnp.maximum(dy - 0.5 * wy, -h)
    return (jnp.maximum(ox, 0.0) / wx) * (jnp.maximum(oy, 0.0) / wy)


def look_cells(
    mass: Float[Array, "..."],
    cx: Float[Array, "..."],
    cy: Float[Array, "..."],
    open_frac: Float[Array, "..."],
    wx: Float[Array, "..."],
    wy: Float[Array, "..."],
    px: Float[Array, "..."],
    py: Float[Array, "..."],
    fov: Float[Array, "..."],
    p_d: Float[Array, "..."],
) -> Float[Array, "..."]:
    """One camera's look: ``mass * (1 - p_d * open * view_fraction)`` (broadcasting).

    The one look rule: the closed loop calls it on whole maps, the rollouts on the planner's
    window of cells (one sample in the reference, the whole batch in the fused kernel).
    """
    seen = open_frac * view_fraction(cx - px, cy - py, wx, wy, fov)
    return mass * (1.0 - p_d * seen)


def look_map(
    mass: Float[Array, "Gy Gx"], grid: SearchGrid, cam_pos: Float[Array, "2"], fov
) -> Float[Array, "Gy Gx"]:
    """:func:`look_cells` of one camera on a whole map."""
    cx, cy = cell_centres(grid)
    return look_cells(
        mass,
        cx[None, :],
        cy[:, None],
        grid.open,
        grid.wx,
        grid.wy,
        cam_pos[0],
        cam_pos[1],
        fov,
        grid.p_d,
    )


def cell_of(
    grid: SearchGrid, pos: Float[Array, "... 2"]
) -> tuple[Int[Array, "..."], Int[Array, "..."]]:
    """``(j, i)``: the cell holding each position (clipped to the map)."""
    gy, gx = grid.open.shape
    i = jnp.clip(jnp.floor((pos[..., 0] - grid.x0) / grid.wx), 0, gx - 1).astype(jnp.int32)
    j = jnp.clip(jnp.floor((pos[..., 1] - grid.y0) / grid.wy), 0, gy - 1).astype(jnp.int32)
    return j, i


def return_lost(
    mass: Float[Array, "Gy Gx"], grid: SearchGrid, before: TrackTable, after: TrackTable
) -> Float[Array, "Gy Gx"]:
    """Put back one target per confirmed track of ``before`` that ``after`` no longer holds.

    A slot is lost when it was CONFIRMED and is not CONFIRMED under the same label after the
    step (deleted, or its slot reused); its target goes back to the cell of its last estimate.
    """
    lost = (before.status == CONFIRMED) & ~(
        (after.status == CONFIRMED) & (after.label == before.label)
    )
    j, i = cell_of(grid, before.mean[:, :2])
    return mass.at[j, i].add(lost.astype(mass.dtype))


def fuse_maps(
    masses: Float[Array, "n Gy Gx"],
    adj: Bool[Array, "n n"],
    *,
    iterations: int,
    rule: str,
    weights: str,
    links: Bool[Array, "L n n"] | None = None,
) -> Float[Array, "n Gy Gx"]:
    """``L`` synchronous iterations of map fusion over the communication graph.

    ``"min"``: ``lambda_i <- min_{j in N(i) ∪ {i}} lambda_j`` cellwise; ``"geometric"``:
    ``log lambda_i <- sum_j W_ij log lambda_j`` with the tracks' consensus weights ``W`` (a
    floor of :data:`LOG_FLOOR`). ``links[l]`` (message loss): the links that work in iteration
    ``l``, as for the tracks.
    """
    n = masses.shape[0]
    eye = jnp.eye(n, dtype=bool)

    def one(l, m):
        a = adj if links is None else adj & links[l]
        if rule == "min":
            big = jnp.asarray(jnp.inf, m.dtype)
            nb = a | eye
            return jnp.min(jnp.where(nb[:, :, None, None], m[None], big), axis=1)
        W = consensus_weights(a, weights).astype(m.dtype)
        logm = jnp.log(jnp.maximum(m, LOG_FLOOR))
        return jnp.exp(jnp.einsum("ij,jab->iab", W, logm))

    if rule not in ("min", "geometric"):
        raise ValueError(f"search.fusion = {rule!r} is not allowed: choose 'min' or 'geometric'")
    return jax.lax.fori_loop(0, iterations, one, masses)


class PlanWindow(NamedTuple):
    """The cells of an agent's map that a rollout imagines (fixed size ``C``).

    Attributes:
        cx: Cell centres x ``[C]``.
        cy: Cell centres y ``[C]``.
        open: Open fractions ``[C]``.
        mass: The agent's ``lambda`` in each cell ``[C]`` (0 for a repeated cell).
        wx: Cell width along x.
        wy: Cell width along y.
        p_d: Detection probability of a look.
    """

    cx: Float[Array, " C"]
    cy: Float[Array, " C"]
    open: Float[Array, " C"]
    mass: Float[Array, " C"]
    wx: Float[Array, ""]
    wy: Float[Array, ""]
    p_d: Float[Array, ""]


def window_size(shape: tuple[int, int], half: int, centres: int) -> int:
    """Cells of :func:`plan_window` for a ``[Gy, Gx]`` map (static)."""
    gy, gx = shape
    if centres * (2 * half + 1) ** 2 >= gx * gy:
        return gx * gy
    return centres * min(2 * half + 1, gy) * min(2 * half + 1, gx)


def plan_window(
    mass: Float[Array, "Gy Gx"], grid: SearchGrid, centres: Float[Array, "k 2"], half: int
) -> PlanWindow:
    """The cells within ``half`` cells of each centre (the planning agents), each once.

    Each centre's window is ``(2 half + 1)^2`` cells, shifted to stay inside the map; a cell in
    two windows keeps its mass once (the others get 0). When the windows would cover as many
    cells as the map, the window is the whole map.
    """
    gy, gx = grid.open.shape
    k = centres.shape[0]
    cxs, cys = cell_centres(grid)
    if window_size((gy, gx), half, k) == gx * gy:
        flat = jnp.arange(gx * gy)
        keep = jnp.ones((gx * gy,), bool)
    else:
        wy_n, wx_n = min(2 * half + 1, gy), min(2 * half + 1, gx)
        j0, i0 = cell_of(grid, centres)
        j0 = jnp.clip(j0 - half, 0, gy - wy_n)
        i0 = jnp.clip(i0 - half, 0, gx - wx_n)
        dj, di = jnp.meshgrid(jnp.arange(wy_n), jnp.arange(wx_n), indexing="ij")
        jj = j0[:, None, None] + dj[None]
        ii = i0[:, None, None] + di[None]
        flat = jnp.sort((jj * gx + ii).ravel())
        keep = jnp.concatenate([jnp.ones((1,), bool), flat[1:] != flat[:-1]])
    j, i = flat // gx, flat % gx
    return PlanWindow(
        cx=cxs[i],
        cy=cys[j],
        open=grid.open[j, i],
        mass=jnp.where(keep, mass[j, i], 0.0),
        wx=grid.wx,
        wy=grid.wy,
        p_d=grid.p_d,
    )


def search_cost_weight(cutoff) -> Float[Array, ""]:
    """GOSPA's cost of one missed target, ``c^2 / 2`` (alpha = 2, p = 2)."""
    return 0.5 * cutoff * cutoff
