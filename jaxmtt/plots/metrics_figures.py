"""Figures of the tracking metrics: OSPA beside GOSPA and its parts, and OSPA per UAV.

* :func:`metrics_figure` — four panels over time, one line per policy (mean over trials, 95%
  band): fleet OSPA, fleet GOSPA, missed targets and false tracks (GOSPA's cardinality parts;
  :mod:`jaxmtt.experiments.tracking_report`);
* :func:`agent_ospa_figure` — one policy's OSPA of each UAV's own picture (mean over trials)
  beside the fleet OSPA (their mean).

UAVs are numbered from 1 in figures (index ``i`` in the arrays is UAV ``i + 1``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from jaxmtt.plots.figures import policy_style, uav_color

if TYPE_CHECKING:
    from jaxmtt.experiments.results import Results

_PANELS = (
    ("ospa", "fleet OSPA (m)"),
    ("gospa", "fleet GOSPA (m)"),
    ("missed", "missed targets"),
    ("false", "false tracks"),
)


def _shade(ax, handoff, t_max) -> None:
    if handoff is not None and handoff[0] < t_max:
        ax.axvspan(
            handoff[0],
            min(handoff[1], t_max),
            facecolor="#fdf0d5",
            edgecolor="#b07c1f",
            linestyle=(0, (2, 2)),
            linewidth=0.8,
            zorder=0,
            gid="handoff",
        )


def _band(ax, t, x, color, ls, marker, label, gid, j, lw=1.6) -> None:
    from jaxmtt.experiments.stats import mean_ci95

    mean, half = mean_ci95(x, axis=0)
    every = max(1, len(t) // 8)
    ax.plot(t, mean, color=color, linestyle=ls, linewidth=lw, marker=marker, ms=4,
            markevery=(j % every, every), label=label, gid=gid)  # fmt: skip
    if np.any(np.isfinite(half)):
        lo = np.maximum(mean - half, 0.0)
        ax.fill_between(t, lo, mean + half, color=color, alpha=0.15, linewidth=0, gid=f"{gid}-ci")


def metrics_figure(
    results: Results,
    *,
    policies: Sequence[str] | None = None,
    handoff: tuple[float, float] | None = None,
) -> Figure:
    """OSPA, GOSPA and GOSPA's missed / false counts over time, one line per policy.

    Args:
        results: A results directory (its trial files are the data).
        policies: Policies to draw (default: all, canonical order).
        handoff: Time window (s) shaded in every panel (None: none).

    Returns:
        The figure; the lines have gids ``<metric>-<policy>`` (metric ``ospa``, ``gospa``,
        ``missed``, ``false``).

    Raises:
        ValueError: An unknown policy, or no finished trial.
    """
    from jaxmtt.experiments.tracking_report import C, P, tracking_series

    names = list(policies) if policies is not None else list(results.policies)
    unknown = [n for n in names if n not in results.policies]
    if unknown or not names:
        raise ValueError(
            f"policies {unknown or names}: choose from {results.policies} (finished trials)"
        )
    sim = results.scenario.sim
    t = sim.period * (np.arange(sim.epochs) + 1)
    fig = Figure(figsize=(8.8, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    for ax, (_, ylabel) in zip(axes, _PANELS, strict=True):
        _shade(ax, handoff, float(t[-1]))
        ax.set_ylabel(ylabel)
        ax.grid(True, color="0.9", linewidth=0.6)
        ax.set_axisbelow(True)
        ax.set_xlim(0.0, float(t[-1]))
    for j, name in enumerate(names):
        series = tracking_series(results, name)
        col, ls, marker = policy_style(name, j)
        n = series["ospa"].shape[0]
        for ax, (key, _) in zip(axes, _PANELS, strict=True):
            label = f"{name} ({n} trial{'s' if n != 1 else ''})" if key == "ospa" else None
            _band(ax, t, series[key], col, ls, marker, label, f"{key}-{name}", j)
    axes[0].set_ylim(0.0, C * 1.02)
    axes[1].set_ylim(bottom=0.0)
    top = max(1.0, results.scenario.num_targets)
    for ax in axes[2:]:
        ax.set_ylim(0.0, top + 0.2)
        ax.set_xlabel("time t (s)")
    handles, labels = axes[0].get_legend_handles_labels()
    if handoff is not None and handoff[0] < t[-1]:
        from matplotlib.patches import Patch

        handles.append(Patch(facecolor="#fdf0d5", edgecolor="#b07c1f", linestyle=(0, (2, 2))))
        labels.append(f"hand-off window ({handoff[0]:g}-{handoff[1]:g} s)")
    fig.legend(handles, labels, loc="outside lower center", ncol=min(3, len(handles)),
               fontsize=8, frameon=False)  # fmt: skip
    fig.suptitle(
        f"OSPA and GOSPA (c = {C:g} m, p = {P:g}, alpha = 2) of each agent's picture, mean over "
        "agents; mean over trials, 95% CI",
        fontsize=10,
    )
    return fig


def agent_ospa_figure(
    results: Results, policy: str, *, handoff: tuple[float, float] | None = None
) -> Figure:
    """OSPA of each UAV's own picture over time (mean over trials), with the fleet OSPA.

    Args:
        results: A results directory.
        policy: The policy drawn.
        handoff: Time window (s) shaded (None: none).

    Returns:
        The figure: lines ``ospa-uav<i>`` (``i`` from 1) and ``ospa-fleet``.

    Raises:
        ValueError: ``policy`` has no finished trials.
    """
    from jaxmtt.experiments.tracking_report import C

    ids = results.trial_ids(policy)
    if not ids:
        raise ValueError(f"policy {policy!r} has no finished trials (have: {results.policies})")
    per = np.stack([results.arrays(policy, k, ("ospa",))["ospa"] for k in ids])
    sim = results.scenario.sim
    t = sim.period * (np.arange(sim.epochs) + 1)
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    _shade(ax, handoff, float(t[-1]))
    for i in range(per.shape[2]):  # widths shrink with the index: coinciding lines all show
        lw = max(1.0, 4.0 - 1.2 * i)
        _band(
            ax, t, per[:, :, i], uav_color(i), "-", None, f"UAV {i + 1}", f"ospa-uav{i + 1}", 0, lw
        )
    _band(ax, t, per.mean(axis=2), "0.15", (0, (5, 2)), None, "fleet (mean of the UAVs)",
          "ospa-fleet", 0, 1.0)  # fmt: skip
    ax.set_xlim(0.0, float(t[-1]))
    ax.set_ylim(0.0, C * 1.02)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel(f"OSPA (m), c = {C:g} m")
    ax.grid(True, color="0.9", linewidth=0.6)
    ax.set_axisbelow(True)
    fig.legend(loc="outside lower center", ncol=min(4, per.shape[2] + 1), fontsize=8,
               frameon=False)  # fmt: skip
    n = len(ids)
    ax.set_title(
        f"{policy}: OSPA of each UAV's picture, mean over {n} trial{'s' if n != 1 else ''}",
        fontsize=10,
    )
    return fig
