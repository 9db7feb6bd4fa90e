"""The figure of a sweep (``jaxmtt run --sweep``): mean fleet OSPA against the swept value.

One panel per swept key: the x axis is that key's values, one line per policy (and, for a grid,
per value of the other keys), the mean fleet OSPA over all epochs with its 95% confidence band
over trials. Drawn on a :class:`matplotlib.figure.Figure` with the Agg canvas, like
:mod:`jaxmtt.plots.figures`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from jaxmtt.plots.figures import policy_style


def sweep_figure(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> Figure:
    """Mean fleet OSPA against each swept key (:func:`jaxmtt.experiments.report.sweep_rows`).

    Args:
        rows: One row per point and policy (``values``, ``policy``, ``ospa_all``,
            ``ospa_all_ci95``).
        keys: The swept keys, in the sweep's order.

    Returns:
        The figure (one panel per key).

    Raises:
        ValueError: Without rows.
    """
    if not rows:
        raise ValueError("a sweep figure needs at least one finished point")
    fig = Figure(figsize=(5.2 * len(keys), 3.6), layout="constrained")
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    for ax, key in zip(axes, keys, strict=True):
        others = [k for k in keys if k != key]
        groups: dict[tuple, list[dict]] = {}
        for r in rows:
            rest = tuple((k, r["values"][k]) for k in others)
            groups.setdefault((r["policy"], rest), []).append(r)
        for (policy, rest), rs in groups.items():
            rs = sorted(rs, key=lambda r: r["values"][key])
            x = np.array([r["values"][key] for r in rs], float)
            y = np.array([r["ospa_all"] for r in rs], float)
            h = np.nan_to_num(np.array([r["ospa_all_ci95"] for r in rs], float))
            color, ls, marker = policy_style(policy, policies.index(policy))
            label = policy + "".join(f", {k} = {v:g}" for k, v in rest)
            ax.plot(x, y, color=color, ls=ls, marker=marker, label=label)
            ax.fill_between(x, y - h, y + h, color=color, alpha=0.15, lw=0)
        ax.set_xlabel(key)
        ax.set_ylabel("mean fleet OSPA, all epochs (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    return fig
