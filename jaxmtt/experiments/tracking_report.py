"""Tracking metrics of a results directory: GOSPA and its parts, OSPA, label switches, fragments.

Computed from the stored trial files with :func:`jaxmtt.metrics.tracking.trial_metrics`
(numpy, no compile). Every number is first computed per agent (each agent's own confirmed
tracks against the existing targets, at the end of each epoch), then averaged over agents (the
fleet value, as the fleet OSPA is), then over epochs within a trial; the 95% interval is over
trials. Counts of label switches and fragmentations are per trial (summed over targets and
epochs, averaged over agents). ``jaxmtt report`` prints the table of :func:`tracking_markdown`;
``jaxmtt plot`` draws :func:`tracking_series`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.metrics.tracking import GATE, METRIC_ARRAYS, TrialMetrics, trial_metrics

if TYPE_CHECKING:
    from jaxmtt.experiments.results import Results

#: OSPA / GOSPA parameters of the reports (the paper's OSPA; GOSPA with alpha = 2).
C, P = 40.0, 2.0

#: Per-epoch series of :func:`tracking_series` (fleet values, ``[n_trials, E]``).
SERIES = ("ospa", "gospa", "localisation", "missed", "false")


def policy_metrics(results: Results, policy: str, *, gate: float = GATE) -> list[TrialMetrics]:
    """The :class:`~jaxmtt.metrics.tracking.TrialMetrics` of every finished trial of ``policy``."""
    steps = results.scenario.sim.steps_per_epoch
    out = []
    for k in results.trial_ids(policy):
        arrays = results.arrays(policy, k, METRIC_ARRAYS)
        out.append(trial_metrics(arrays, steps, c=C, p=P, gate=gate))
    return out


def tracking_series(results: Results, policy: str) -> dict[str, np.ndarray]:
    """Fleet (mean over agents) per-epoch series ``[n_trials, E]`` of :data:`SERIES`."""
    ms = policy_metrics(results, policy)
    E = results.scenario.sim.epochs
    return {
        name: np.stack([getattr(m, name).mean(axis=1) for m in ms]) if ms else np.zeros((0, E))
        for name in SERIES
    }


def tracking_rows(results: Results) -> list[dict]:
    """One row per policy: means and 95% half-widths over trials of each metric."""
    rows = []
    for policy in results.policies:
        ms = policy_metrics(results, policy)
        row: dict = {"policy": policy, "trials": len(ms)}
        per_trial = {name: [getattr(m, name).mean() for m in ms] for name in SERIES}
        per_trial["switches"] = [m.switches.sum(axis=1).mean() for m in ms]
        per_trial["fragmentations"] = [m.fragmentations.sum(axis=1).mean() for m in ms]
        for name, values in per_trial.items():
            mean, half = mean_ci95(np.asarray(values, dtype=float))
            row[name], row[f"{name}_ci95"] = float(mean), float(half)
        rows.append(row)
    return rows


def format_ci(mean: float, half: float, digits: int = 2) -> str:
    """``mean ± half`` with ``digits`` decimals (``n/a`` for a nan mean, no ``±`` without one)."""
    if math.isnan(mean):
        return "n/a"
    if math.isnan(half):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def tracking_markdown(results: Results) -> list[str]:
    """The report's tracking-metrics table and its definitions, as Markdown lines."""
    rows = tracking_rows(results)
    lines = [
        "",
        f"Tracking metrics (c = {C:g} m, p = {P:g}; each agent's confirmed tracks against the "
        "existing targets at the end of every epoch, averaged over agents, then over epochs; ± "
        "over trials). GOSPA (alpha = 2) = (loc^p + c^p/2 (missed + false))^(1/p): loc is "
        "its localisation part (m), missed / false the mean numbers of targets without a "
        f"track and of tracks without a target within c. Label switches and fragmentations "
        f"per trial (summed over targets, averaged over agents; association gate {GATE:g} m): "
        "see docs/metrics.md.",
        "",
        "| policy | trials | OSPA | GOSPA | GOSPA loc | missed | false | label switches | "
        "fragmentations |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        cells = [format_ci(r[k], r[f"{k}_ci95"]) for k in (*SERIES, "switches", "fragmentations")]
        lines.append(f"| {r['policy']} | {r['trials']} | " + " | ".join(cells) + " |")
    return lines
