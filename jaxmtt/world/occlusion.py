"""Occlusion map: regions (vegetation) in which no camera sees a target.

Regions are axis-aligned rectangles and simple polygons, stored as fixed-shape arrays:

* ``rects[K, 4]`` rows ``(x_min, x_max, y_min, y_max)`` (boundary counts as inside);
* ``polys[P, V, 2]`` vertices, each polygon padded to ``V`` vertices by repeating its last vertex
  (zero-length closing edges do not change the even-odd crossing test).

``occluded(map, pos)`` is a pure, vmappable function of arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float


class OcclusionMap(NamedTuple):
    """Occluding regions as arrays (see module docstring)."""

    rects: Float[Array, "K 4"]
    polys: Float[Array, "P V 2"]


def make_occlusion(
    rects: Sequence[Sequence[float]] = (),
    polygons: Sequence[Sequence[Sequence[float]]] = (),
) -> OcclusionMap:
    """Build an :class:`OcclusionMap` from Python lists (validated).

    Args:
        rects: Rectangles ``(x_min, x_max, y_min, y_max)``.
        polygons: Polygons, each a list of at least 3 ``(x, y)`` vertices.

    Raises:
        ValueError: If a rectangle has min > max or a polygon has fewer than 3 vertices.
    """
    if any(isinstance(v, jax.Array) for v in (rects, *polygons)):
        return _occlusion_from_arrays(rects, polygons)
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
    return OcclusionMap(rects=jnp.asarray(r, jnp.float32), polys=jnp.asarray(p, jnp.float32))


def _occlusion_from_arrays(rects, polygons) -> OcclusionMap:
    """The same map from arrays (a scenario's numbers passed as data; validated by the config).

    ``rects`` is ``[K, 4]`` (or an empty tuple), each polygon ``[V_i, 2]``; the layout and the
    padding are those of the Python-list path, so both give equal arrays.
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
    return OcclusionMap(rects=r.astype(jnp.float32), polys=p)


def _in_polygon(poly: Float[Array, "V 2"], pos: Float[Array, "2"]) -> Bool[Array, ""]:
    x, y = pos[0], pos[1]
    xi, yi = poly[:, 0], poly[:, 1]
    xj, yj = jnp.roll(xi, 1), jnp.roll(yi, 1)
    straddles = (yi > y) != (yj > y)
    denom = jnp.where(straddles, yj - yi, 1.0)
    x_cross = xi + (y - yi) * (xj - xi) / denom
    crossings = straddles & (x < x_cross)
    return (jnp.sum(crossings) % 2) == 1


def occluded(occ: OcclusionMap, pos: Float[Array, "2"]) -> Bool[Array, ""]:
    """Whether a position lies inside any occluding region."""
    pos = jnp.asarray(pos)
    r = occ.rects.astype(pos.dtype)
    in_rect = (pos[0] >= r[:, 0]) & (pos[0] <= r[:, 1]) & (pos[1] >= r[:, 2]) & (pos[1] <= r[:, 3])
    any_rect = jnp.any(in_rect) if r.shape[0] else jnp.asarray(False)
    if occ.polys.shape[0]:
        polys = occ.polys.astype(pos.dtype)
        in_poly = jax.vmap(_in_polygon, in_axes=(0, None))(polys, pos)
        return any_rect | jnp.any(in_poly)
    return any_rect


def occluded_batch(occ: OcclusionMap, pos: Float[Array, "K 2"]) -> Bool[Array, " K"]:
    """:func:`occluded` for many positions."""
    return jax.vmap(occluded, in_axes=(None, 0))(occ, pos)
