"""Occlusion map: regions (vegetation) in which no camera sees a target.

Regions are axis-aligned rectangles, simple polygons and circles, stored as fixed-shape arrays:

* ``rects[K, 4]`` rows ``(x_min, x_max, y_min, y_max)`` (boundary counts as inside);
* ``polys[P, V, 2]`` vertices, each polygon padded to ``V`` vertices by repeating its last vertex
  (zero-length closing edges do not change the even-odd crossing test);
* ``circles[C, 3]`` rows ``(x, y, r)``: the closed disc ``(px - x)^2 + (py - y)^2 <= r^2`` (a
  point on the circle counts as inside, like a rectangle's boundary). A row with ``r <= 0`` is
  padding and never occludes, even at its centre: fixed-capacity maps (the per-trial random
  forest, :mod:`jaxmtt.world.forest`) fill their unused rows with zeros.

``occluded(map, pos)`` is a pure, vmappable function of arrays. Its tests are written once as
broadcastable entry-level functions, :func:`in_rect`, :func:`edge_crossing` and
:func:`in_circles`, which the planner's fused Q kernel (``jaxmtt.planning.fused._visible``) calls
too, on its ``[tracks, batch]`` sample positions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

    from jaxmtt.config import MapConfig


#: The circles of a map without circles (the default of :attr:`OcclusionMap.circles`).
NO_CIRCLES = np.zeros((0, 3), np.float32)


class OcclusionMap(NamedTuple):
    """Occluding regions as arrays (see module docstring)."""

    rects: Float[Array, "K 4"]
    polys: Float[Array, "P V 2"]
    circles: Float[Array, "C 3"] = NO_CIRCLES


def circle_rows(circles: Sequence[Sequence[float]]) -> np.ndarray:
    """Circles ``(x, y, r)`` as a float32 ``[C, 3]`` array (validated: 3 numbers, ``r > 0``).

    Raises:
        ValueError: If a row does not have 3 numbers or its radius is not positive.
    """
    c = np.zeros((len(circles), 3))
    for i, row in enumerate(circles):
        if len(row) != 3:
            raise ValueError(f"circles[{i}] must have 3 numbers (x, y, r)")
        x, y, r = (float(v) for v in row)
        if not r > 0:
            raise ValueError(f"circles[{i}] = {list(row)}: need r > 0")
        c[i] = (x, y, r)
    return c.astype(np.float32)


def with_circles(occ: OcclusionMap, circles: Float[Array, "C2 3"]) -> OcclusionMap:
    """``occ`` with ``circles`` appended to its own (e.g. a trial's random forest)."""
    own = jnp.asarray(occ.circles)
    extra = jnp.asarray(circles).astype(own.dtype)
    return occ._replace(circles=jnp.concatenate([own, extra], axis=0))


def map_occlusion(map_cfg: MapConfig) -> OcclusionMap:
    """The occluding regions of a map configuration as arrays (:func:`make_occlusion`)."""
    return make_occlusion(map_cfg.rects, map_cfg.polygons, map_cfg.circles)


def make_occlusion(
    rects: Sequence[Sequence[float]] = (),
    polygons: Sequence[Sequence[Sequence[float]]] = (),
    circles: Sequence[Sequence[float]] = (),
) -> OcclusionMap:
    """Build an :class:`OcclusionMap` from Python lists (validated).

    Args:
        rects: Rectangles ``(x_min, x_max, y_min, y_max)``.
        polygons: Polygons, each a list of at least 3 ``(x, y)`` vertices.
        circles: Circles ``(x, y, r)`` with ``r > 0``.

    Raises:
        ValueError: If a rectangle has min > max, a polygon has fewer than 3 vertices or a
            circle a radius <= 0.
    """
    if any(isinstance(v, jax.Array) for v in (rects, circles, *polygons)):
        return _occlusion_from_arrays(rects, polygons, circles)
    r = np.zeros((len(rects), 4))
    for i, rect in enumerate(rects):
        if len(rect) != 4:
            raise ValueError(f"rects[{i}] must have 4 numbers (x_min, x_max, y_min, y_max)")
        x0, x1, y0, y1 = (float(v) for v in rect)
        if not (x0 <= x1 and y0 <= y1):
            raise ValueError(f"rects[{i}] = {list(rect)}: need x_min <= x_max and y_min <= y_max")
        r[i] = (x0, x1, y0, y1)
    v_max = max([3] + [len(p) for p in polygons])
    p = np.zeros((len(polygons), v_max, 2))
    for i, poly in enumerate(polygons):
        arr = np.asarray(poly, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
            raise ValueError(f"polygons[{i}] must be a list of >= 3 (x, y) vertices")
        p[i, : len(arr)] = arr
        p[i, len(arr) :] = arr[-1]
    return OcclusionMap(
        rects=jnp.asarray(r, jnp.float32),
        polys=jnp.asarray(p, jnp.float32),
        circles=jnp.asarray(circle_rows(circles)),
    )


def _occlusion_from_arrays(rects, polygons, circles=()) -> OcclusionMap:
    """The same map from arrays (a scenario's numbers passed as data; validated by the config).

    ``rects`` is ``[K, 4]`` (or an empty tuple), each polygon ``[V_i, 2]``, ``circles``
    ``[C, 3]`` (or an empty tuple); the layout and the padding are those of the Python-list
    path, so both give equal arrays.
    """
    r = jnp.asarray(rects, jnp.float32).reshape(-1, 4) if len(rects) else jnp.zeros((0, 4))
    v_max = max([3] + [len(p) for p in polygons])
    padded = [
        jnp.concatenate(
            [
                jnp.asarray(p, jnp.float32),
                jnp.broadcast_to(jnp.asarray(p[-1], jnp.float32), (v_max - len(p), 2)),
            ]
        )
        for p in polygons
    ]
    p = jnp.stack(padded) if padded else jnp.zeros((0, v_max, 2), jnp.float32)
    c = jnp.asarray(circles, jnp.float32).reshape(-1, 3) if len(circles) else jnp.zeros((0, 3))
    return OcclusionMap(rects=r.astype(jnp.float32), polys=p, circles=c.astype(jnp.float32))


def in_rect(
    x0: Float[Array, "..."],
    x1: Float[Array, "..."],
    y0: Float[Array, "..."],
    y1: Float[Array, "..."],
    x: Float[Array, "..."],
    y: Float[Array, "..."],
) -> Bool[Array, "..."]:
    """Whether ``(x, y)`` lies in the rectangle ``[x0, x1] x [y0, y1]`` (boundary inside)."""
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def edge_crossing(
    xi: Float[Array, "..."],
    yi: Float[Array, "..."],
    xj: Float[Array, "..."],
    yj: Float[Array, "..."],
    x: Float[Array, "..."],
    y: Float[Array, "..."],
) -> Bool[Array, "..."]:
    """Whether the edge ``(xi, yi) - (xj, yj)`` crosses the ray from ``(x, y)`` toward ``+x``.

    The even-odd test's one edge: a point is inside a polygon when an odd number of its edges
    cross (broadcasting).
    """
    straddles = (yi > y) != (yj > y)
    denom = jnp.where(straddles, yj - yi, 1.0)
    x_cross = xi + (y - yi) * (xj - xi) / denom
    return straddles & (x < x_cross)


def _in_polygon(poly: Float[Array, "V 2"], pos: Float[Array, "2"]) -> Bool[Array, ""]:
    xi, yi = poly[:, 0], poly[:, 1]
    xj, yj = jnp.roll(xi, 1), jnp.roll(yi, 1)
    crossings = edge_crossing(xi, yi, xj, yj, pos[0], pos[1])
    return (jnp.sum(crossings) % 2) == 1


def in_circles(
    circles: Float[Array, "C 3"], x: Float[Array, "..."], y: Float[Array, "..."]
) -> Bool[Array, "... C"]:
    """Whether each point ``(x, y)`` lies in each circle (closed disc; ``r <= 0`` rows: never).

    The one formula of the circle test, ``dx * dx + dy * dy <= r * r`` with ``r > 0``, shared by
    :func:`occluded` and the planner's fused kernel; the circle axis is the last (minor) one.
    """
    cx, cy, cr = circles[:, 0], circles[:, 1], circles[:, 2]
    dx = x[..., None] - cx
    dy = y[..., None] - cy
    return (dx * dx + dy * dy <= cr * cr) & (cr > 0)


def occluded(occ: OcclusionMap, pos: Float[Array, "2"]) -> Bool[Array, ""]:
    """Whether a position lies inside any occluding region."""
    pos = jnp.asarray(pos)
    r = occ.rects.astype(pos.dtype)
    inside = in_rect(r[:, 0], r[:, 1], r[:, 2], r[:, 3], pos[0], pos[1])
    out = jnp.any(inside) if r.shape[0] else jnp.asarray(False)
    if occ.polys.shape[0]:
        polys = occ.polys.astype(pos.dtype)
        in_poly = jax.vmap(_in_polygon, in_axes=(0, None))(polys, pos)
        out = out | jnp.any(in_poly)
    if occ.circles.shape[0]:
        out = out | jnp.any(in_circles(jnp.asarray(occ.circles, pos.dtype), pos[0], pos[1]))
    return out


def occluded_batch(occ: OcclusionMap, pos: Float[Array, "K 2"]) -> Bool[Array, " K"]:
    """:func:`occluded` for many positions."""
    return jax.vmap(occluded, in_axes=(None, 0))(occ, pos)
