"""Figures of search and track: targets held and found, the search map's calibration, snapshots.

* :func:`held_figure` — the fraction of the existing targets held (instantaneous) and found
  (held at least once so far), one line per policy, mean over trials with a 95% band;
* :func:`calibration_figure` — the map's ``Σ λ`` against the true number of existing targets
  not held, per agent (mean over agents) and for the fleet, one colour per policy;
* :func:`search_snapshots_figure` — one trial's fleet search map (the cellwise minimum of the
  agents' ``λ``) at a few epoch ends, with the UAVs and their fields of view, the fleet's
  confirmed tracks and the true targets.

The first two take the per-epoch series of :func:`jaxmtt.experiments.search_report.
metrics_series` (one dictionary per policy), the third a trial's arrays, so that all of them draw
synthetic data as well as a results directory's. Definitions: ``docs/metrics.md``, "Search and
discovery"; the figures: ``docs/plots.md``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon, Rectangle

from jaxmtt.plots.figures import (
    VEG_EDGE,
    VEG_HATCH,
    _fov_patch,
    _track_marker,
    policy_style,
    uav_color,
)
from jaxmtt.plots.metrics_figures import _shade

if TYPE_CHECKING:
    from jaxtyping import Float

    from jaxmtt.config import MapConfig

#: Colour map of the search map's ``λ``: white (no undetected target expected) to mid grey, so
#: that the UAV colours, the black targets and the green vegetation stay readable on it.
SEARCH_CMAP = ListedColormap(colormaps["Greys"](np.linspace(0.0, 0.6, 256)), name="search")


def _finite_band(ax, t, x, color, ls, marker, label, gid, j, *, lo=0.0, hi=None) -> None:
    from jaxmtt.experiments.search_report import finite_mean_ci95

    mean, half = finite_mean_ci95(x)
    every = max(1, len(t) // 8)
    ax.plot(t, mean, color=color, linestyle=ls, linewidth=1.6, marker=marker, ms=4,
            markevery=(j % every, every), label=label, gid=gid)  # fmt: skip
    if np.any(np.isfinite(half)):
        low, high = mean - half, mean + half
        low = np.maximum(low, lo)
        high = high if hi is None else np.minimum(high, hi)
        ax.fill_between(t, low, high, color=color, alpha=0.15, linewidth=0, gid=f"{gid}-ci")


def _trials(series: Mapping[str, np.ndarray], key: str) -> int:
    return int(np.asarray(series[key]).shape[0])


def held_figure(
    series: Mapping[str, Mapping[str, np.ndarray]],
    time_s: Float[np.ndarray, " E"],
    *,
    handoff: tuple[float, float] | None = None,
) -> Figure:
    """Targets held and found over time, one line per policy (mean over trials, 95% band).

    Args:
        series: Per policy (in drawing order), the series of
            :func:`jaxmtt.experiments.search_report.metrics_series`: ``held`` and ``found``,
            ``[n_trials, E]`` fractions of the existing targets (``nan`` where none exists: left
            out of that epoch's mean).
        time_s: Epoch end times (s).
        handoff: Time window (s) shaded in both panels (None: none).

    Returns:
        The figure: two axes (held, found) with lines ``held-<policy>`` and ``found-<policy>``
        and their bands ``<line>-ci``.

    Raises:
        ValueError: No policy, or a series that is not ``[n_trials, E]`` with at least one
            trial.
    """
    t = np.asarray(time_s, dtype=float)
    if not series:
        raise ValueError("held_figure: no policy to draw")
    for name, s in series.items():
        for key in ("held", "found"):
            a = np.asarray(s[key])
            if a.ndim != 2 or a.shape[1] != t.size or a.shape[0] == 0:
                raise ValueError(
                    f"policy {name!r}: series {key!r} has shape {list(a.shape)}, expected "
                    f"[n_trials >= 1, {t.size}]"
                )
    fig = Figure(figsize=(8.8, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2, sharey=True)
    panels = (("held", "targets held (fraction)"), ("found", "targets found so far (fraction)"))
    for ax, (_, ylabel) in zip(axes, panels, strict=True):
        _shade(ax, handoff, float(t[-1]))
        ax.set_ylabel(ylabel)
        ax.set_xlabel("time t (s)")
        ax.grid(True, color="0.9", linewidth=0.6)
        ax.set_axisbelow(True)
        ax.set_xlim(0.0, float(t[-1]))
        ax.set_ylim(0.0, 1.04)
    for j, (name, s) in enumerate(series.items()):
        col, ls, marker = policy_style(name, j)
        n = _trials(s, "held")
        for ax, (key, _) in zip(axes, panels, strict=True):
            label = f"{name} ({n} trial{'s' if n != 1 else ''})" if key == "held" else None
            _finite_band(ax, t, s[key], col, ls, marker, label, f"{key}-{name}", j, hi=1.0)
    axes[1].tick_params(labelleft=True)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(handles)),
               fontsize=8, frameon=False)  # fmt: skip
    fig.suptitle(
        "Existing targets held (a confirmed track within 10 m) and found (held at least once "
        "so far); mean over trials, 95% CI",
        fontsize=10,
    )
    return fig


def calibration_figure(
    series: Mapping[str, Mapping[str, np.ndarray]],
    time_s: Float[np.ndarray, " E"],
    *,
    handoff: tuple[float, float] | None = None,
) -> Figure:
    """The search map's ``Σ λ`` against the true number of targets not held, over time.

    Left: each agent's ``Σ λ`` against the existing targets its own confirmed tracks do not
    hold, both averaged over agents; right: ``Σ`` of the fleet map (the cellwise minimum over
    agents) against the existing targets no agent holds. One colour per policy: ``Σ λ`` solid
    (with the policy's marker), the true number dotted; means over trials with 95% bands.

    Args:
        series: Per policy, the series of :func:`jaxmtt.experiments.search_report.
            metrics_series`: ``mass_agent``, ``unheld_agent``, ``mass_fleet``,
            ``unheld_fleet`` ``[n_trials, E]`` (``[0, E]``: no trial of the policy has that
            map array; the policy is then left out of that panel).
        time_s: Epoch end times (s).
        handoff: Time window (s) shaded (None: none).

    Returns:
        The figure: two axes with lines ``mass_agent-<policy>``, ``unheld_agent-<policy>``,
        ``mass_fleet-<policy>``, ``unheld_fleet-<policy>``.

    Raises:
        ValueError: No policy has a search map series.
    """
    t = np.asarray(time_s, dtype=float)
    have = {
        name: s
        for name, s in series.items()
        if _trials(s, "mass_agent") or _trials(s, "mass_fleet")
    }
    if not have:
        raise ValueError(
            "calibration_figure: no trial has a search map (search_mass / search_map arrays)"
        )
    fig = Figure(figsize=(8.8, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2, sharey=True)
    titles = (
        "each agent's map (mean over agents)",
        "fleet map (cellwise minimum over agents)",
    )
    top = 1.0
    for ax, side, title in zip(axes, ("agent", "fleet"), titles, strict=True):
        _shade(ax, handoff, float(t[-1]))
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("time t (s)")
        ax.grid(True, color="0.9", linewidth=0.6)
        ax.set_axisbelow(True)
        ax.set_xlim(0.0, float(t[-1]))
        for j, (name, s) in enumerate(have.items()):
            if not _trials(s, f"mass_{side}"):
                continue
            col, _, marker = policy_style(name, j)
            mass, unheld = np.asarray(s[f"mass_{side}"]), np.asarray(s[f"unheld_{side}"])
            n = mass.shape[0]
            label = f"{name} ({n} trial{'s' if n != 1 else ''})"
            _finite_band(ax, t, mass, col, "-", marker, label, f"mass_{side}-{name}", j)
            _finite_band(ax, t, unheld, col, (0, (1, 1.5)), None, None, f"unheld_{side}-{name}", j)
            top = max(top, float(np.nanmax(mass)), float(np.nanmax(unheld)))
    axes[0].set_ylabel("undetected targets")
    axes[1].tick_params(labelleft=True)
    axes[0].set_ylim(0.0, 1.08 * top)
    handles, labels = [], []
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    handles += [
        Line2D([], [], color="0.3", linestyle="-"),
        Line2D([], [], color="0.3", linestyle=(0, (1, 1.5))),
    ]
    labels += ["Σλ of the map", "true number not held"]
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(handles)),
               fontsize=8, frameon=False)  # fmt: skip
    fig.suptitle(
        "Search-map calibration: expected (Σλ) against true number of existing targets not "
        "held; mean over trials, 95% CI",
        fontsize=10,
    )
    return fig


def snapshot_epochs(n_epochs: int, count: int = 4) -> list[int]:
    """``count`` epochs spread evenly from the first to the last (fewer when ``E < count``)."""
    if n_epochs < 1:
        return []
    return sorted({int(round(v)) for v in np.linspace(0, n_epochs - 1, min(count, n_epochs))})


def _outline_vegetation(ax, map_cfg: MapConfig, circles: np.ndarray | None) -> None:
    """Vegetation as hatched outlines (no fill: the map image stays visible under it)."""
    style = {"facecolor": "none", "edgecolor": VEG_EDGE, "hatch": VEG_HATCH, "linewidth": 0.6,
             "alpha": 0.6, "zorder": 2}  # fmt: skip
    for i, (x0, x1, y0, y1) in enumerate(map_cfg.rects):
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, gid=f"vegetation-{i}", **style))
    for i, pts in enumerate(map_cfg.polygons):
        ax.add_patch(Polygon(np.asarray(pts), closed=True, gid=f"vegetation-poly-{i}", **style))
    rows = [*map_cfg.circles]
    if circles is not None:
        rows += [tuple(r) for r in np.asarray(circles, float).reshape(-1, 3) if r[2] > 0]
    for i, (cx, cy, cr) in enumerate(rows):
        ax.add_patch(Circle((cx, cy), cr, gid=f"vegetation-circle-{i}", **style))


def search_snapshots_figure(
    arrays: Mapping[str, np.ndarray],
    *,
    extent: tuple[float, float, float, float],
    fov: Sequence[float],
    steps_per_epoch: int,
    period: float,
    epochs: Sequence[int] | None = None,
    map_cfg: MapConfig | None = None,
    title: str | None = None,
) -> Figure:
    """One trial's fleet search map at a few epoch ends, with UAVs, FoVs, tracks and targets.

    Each panel shows ``search_map[e]`` (``λ`` per cell, the cellwise minimum over agents, at the
    end of epoch ``e``) as an image over the map extent (row ``j`` = y cell ``j`` from
    ``y_min``, column ``i`` = x cell ``i`` from ``x_min``), each UAV at the epoch end (sensing
    instant ``(e + 1) * steps_per_epoch``) with its field of view (the square of side ``fov[i]``
    centred on it), every agent's confirmed tracks (hollow markers in the UAV's colour) and the
    targets that exist then (black dots).

    Args:
        arrays: A trial's arrays: ``search_map [E, Gy, Gx]``, ``agent_pos [S, n, 2]``,
            ``tracks_mean [E, n, T, 4]``, ``tracks_status [E, n, T]``, ``truth_pos [S, K, 2]``,
            ``truth_exists [S, K]`` (``map_circles`` too for a forest, with ``map_cfg``).
        extent: ``(x_min, x_max, y_min, y_max)`` of the map grid (m).
        fov: Side of each UAV's square field of view (m), ``n`` values.
        steps_per_epoch: Sensing steps per epoch.
        period: Epoch length (s).
        epochs: Epoch indices (0-based) drawn, one panel each (default: 4 spread evenly,
            :func:`snapshot_epochs`).
        map_cfg: The map, to outline its vegetation (None: none).
        title: Figure title (default: names the contents).

    Returns:
        The figure: one axes per epoch (title ``t = <s> s, Σλ = ...``) with the image
        ``search-map-<e>``, patches ``fov-<i>-<e>``, lines ``uav-<i>-<e>``,
        ``track-<i>-<e>`` and ``truth-<e>``, and a colour bar of ``λ``.

    Raises:
        ValueError: ``search_map`` is missing or not ``[E, Gy, Gx]``, an epoch out of range,
            or ``fov`` does not give one side per UAV.
    """
    from jaxmtt.types import CONFIRMED

    if "search_map" not in arrays:
        raise ValueError("trial arrays lack search_map (this trial has no search map)")
    smap = np.asarray(arrays["search_map"], dtype=float)
    if smap.ndim != 3:
        raise ValueError(f"search_map has shape {list(smap.shape)}, expected [E, Gy, Gx]")
    n_epochs = smap.shape[0]
    agent_pos = np.asarray(arrays["agent_pos"])
    mean = np.asarray(arrays["tracks_mean"])
    status = np.asarray(arrays["tracks_status"])
    truth_pos = np.asarray(arrays["truth_pos"])
    truth_exists = np.asarray(arrays["truth_exists"], dtype=bool)
    n = agent_pos.shape[1]
    fov = [float(f) for f in fov]
    if len(fov) != n:
        raise ValueError(f"fov gives {len(fov)} sides for {n} UAVs")
    chosen = snapshot_epochs(n_epochs) if epochs is None else [int(e) for e in epochs]
    bad = [e for e in chosen if not 0 <= e < n_epochs]
    if bad or not chosen:
        raise ValueError(f"epochs {bad or chosen}: choose indices in [0, {n_epochs - 1}]")
    x0, x1, y0, y1 = (float(v) for v in extent)
    # the colour scale of the bulk of the cells: a lost track's returned target (one cell of
    # about 1) would otherwise wash the prior's few hundredths out to white
    vmax = max(float(np.percentile(smap[chosen], 99.5)), 1e-12)
    cols = min(len(chosen), 2) if len(chosen) == 4 else len(chosen)
    rows = -(-len(chosen) // cols)
    w = 3.6 * cols
    h = 3.6 * rows * (y1 - y0) / (x1 - x0) + 1.2
    fig = Figure(figsize=(w + 1.0, h), layout="constrained")
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False).ravel())
    circles = arrays.get("map_circles")
    image = None
    for ax, e in zip(axes, chosen, strict=False):
        s = min((e + 1) * steps_per_epoch, agent_pos.shape[0] - 1)
        image = ax.imshow(smap[e], origin="lower", extent=(x0, x1, y0, y1), cmap=SEARCH_CMAP,
                          vmin=0.0, vmax=vmax, interpolation="nearest", zorder=0,
                          gid=f"search-map-{e}")  # fmt: skip
        if map_cfg is not None:
            _outline_vegetation(ax, map_cfg, circles)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="0.3",
                               linewidth=0.8, zorder=1, gid="map-bounds"))  # fmt: skip
        for i in range(n):
            col = uav_color(i)
            ax.add_patch(_fov_patch(agent_pos[s, i], fov[i], col, linewidth=1.4, zorder=5,
                                    gid=f"fov-{i}-{e}"))  # fmt: skip
            ax.plot(*agent_pos[s, i], marker="P", ms=7, color=col, markeredgecolor="white",
                    linestyle="none", zorder=6, gid=f"uav-{i}-{e}",
                    label=f"UAV {i + 1} and FoV")  # fmt: skip
            ok = status[e, i] == CONFIRMED
            ax.plot(mean[e, i, ok, 0], mean[e, i, ok, 1], **_track_marker(i), zorder=7,
                    gid=f"track-{i}-{e}", label=f"UAV {i + 1} confirmed tracks")  # fmt: skip
        ex = truth_exists[s]
        ax.plot(truth_pos[s, ex, 0], truth_pos[s, ex, 1], "o", ms=4, color="black",
                markeredgecolor="white", markeredgewidth=0.6, linestyle="none", zorder=8,
                gid=f"truth-{e}", label="true targets")  # fmt: skip
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=7)
        ax.set_title(f"t = {(e + 1) * period:g} s, Σλ = {smap[e].sum():.2f}", fontsize=9)
    for ax in axes[len(chosen) :]:
        ax.set_visible(False)
    for ax in axes[(rows - 1) * cols :]:
        ax.set_xlabel("x (m)", fontsize=8)
    for ax in axes[::cols]:
        ax.set_ylabel("y (m)", fontsize=8)
    fig.colorbar(image, ax=list(axes[: len(chosen)]), shrink=0.8, label="λ per cell (fleet map)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(handles)),
               fontsize=7, frameon=False)  # fmt: skip
    fig.suptitle(
        title or "Search map of undetected targets (cellwise minimum over agents) at epoch ends",
        fontsize=10,
    )
    return fig
