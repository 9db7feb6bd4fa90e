"""Search-and-track metrics of a results directory: first detection, targets found, map calibration.

Computed from the stored trial files with :func:`jaxmtt.metrics.search.trial_search_metrics`
(``docs/metrics.md``, "Search and discovery"). Per policy:

* the **time to first detection**: the median over every (trial, target) pair of a target that
  exists at some epoch end, a never-found target counting as ``inf`` (so the median is ``inf``
  when half of them or more are never found), and the **fraction never found**;
* the fraction of the existing targets **found** by the last epoch, and the fraction **held**
  (mean over all epochs, and over the epochs ending after ``t = 20 s``);
* with a search map (the optional arrays :data:`~jaxmtt.metrics.search.MAP_ARRAYS`, only in the
  trials of scenarios that have one): the **map calibration** over the epochs ending after
  ``t = 20 s``: the mean ``Σ λ`` (each agent's, mean over agents; the fleet's, ``Σ`` of the
  cellwise minimum map) against the mean true number of existing targets that the agent (the
  fleet) does not hold, and their difference (positive: the map expects more unfound targets
  than there are).

The ``±`` are 95% intervals over trials (each trial one sample). ``jaxmtt report`` prints
:func:`search_markdown`; ``jaxmtt plot`` draws :func:`search_series`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.experiments.tracking_report import format_ci
from jaxmtt.metrics.search import MAP_ARRAYS, SEARCH_ARRAYS, SearchMetrics, trial_search_metrics

if TYPE_CHECKING:
    from jaxtyping import Float

    from jaxmtt.experiments.results import Results

#: The calibration summary is over the epochs ending after this time (s), as "all held" is.
CALIBRATION_AFTER = 20.0

#: Per-epoch series of :func:`search_series` (``[n_trials, E]``); the ``mass_*`` and
#: ``unheld_*`` ones only from trials with a search map.
SERIES = ("held", "found", "mass_agent", "unheld_agent", "mass_fleet", "unheld_fleet")


def policy_search(results: Results, policy: str) -> list[SearchMetrics]:
    """The :class:`~jaxmtt.metrics.search.SearchMetrics` of every finished trial of ``policy``."""
    sim = results.scenario.sim
    return [
        trial_search_metrics(
            results.arrays(policy, k, SEARCH_ARRAYS, optional=MAP_ARRAYS),
            sim.steps_per_epoch,
            sim.period,
        )
        for k in results.trial_ids(policy)
    ]


def metrics_series(ms: list[SearchMetrics], epochs: int) -> dict[str, np.ndarray]:
    """Per-epoch series ``[n_trials, E]`` of :data:`SERIES` from trials' metrics.

    ``held`` and ``found`` are the fractions of the existing targets (every trial);
    ``mass_agent`` / ``unheld_agent`` are means over agents and come from the trials with a
    ``search_mass``, ``mass_fleet`` / ``unheld_fleet`` from those with a ``search_map`` (no row
    when a trial lacks it: ``[0, E]`` when none has it).
    """
    out = {
        "held": np.stack([m.frac_held for m in ms]) if ms else np.zeros((0, epochs)),
        "found": np.stack([m.frac_found for m in ms]) if ms else np.zeros((0, epochs)),
    }
    agent = [m for m in ms if m.mass_agent is not None]
    fleet = [m for m in ms if m.mass_fleet is not None]
    out["mass_agent"] = np.array([m.mass_agent.mean(axis=1) for m in agent]).reshape(-1, epochs)
    out["unheld_agent"] = np.array([m.unheld_agent.mean(axis=1) for m in agent]).reshape(-1, epochs)
    out["mass_fleet"] = np.array([m.mass_fleet for m in fleet]).reshape(-1, epochs)
    out["unheld_fleet"] = np.array([m.unheld_fleet for m in fleet], float).reshape(-1, epochs)
    return out


def search_series(results: Results, policy: str) -> dict[str, np.ndarray]:
    """Per-epoch series ``[n_trials, E]`` of :data:`SERIES` of a policy (:func:`metrics_series`)."""
    return metrics_series(policy_search(results, policy), results.scenario.sim.epochs)


def finite_mean_ci95(
    x: Float[np.ndarray, "N E"],
) -> tuple[Float[np.ndarray, " E"], Float[np.ndarray, " E"]]:
    """Mean and 95% half-width over rows, per column, of the finite entries only.

    A fraction is ``nan`` at an epoch where no target exists; that trial is left out of that
    epoch's mean (``nan`` when no trial has a finite entry, half-width ``nan`` below 2).
    """
    x = np.asarray(x, dtype=float)
    mean = np.full(x.shape[1], math.nan)
    half = np.full(x.shape[1], math.nan)
    for e in range(x.shape[1]):
        col = x[np.isfinite(x[:, e]), e]
        if col.size:
            mean[e], half[e] = mean_ci95(col)
    return mean, half


def _late(ms: SearchMetrics, after: float) -> np.ndarray:
    return ms.time_s > after + 1e-9


def search_row(ms: list[SearchMetrics], after: float = CALIBRATION_AFTER) -> dict:
    """The report's figures of one policy from its trials' metrics.

    Keys: ``trials``; ``first_detection_median_s`` (median over (trial, target) pairs with a
    target to find, never found = ``inf``; ``nan`` without any such pair), ``never_found``
    (fraction of those pairs); and mean / ``_ci95`` over trials of ``found_end`` (fraction
    found at the last epoch), ``held_all`` and ``held_late`` (mean fraction held over all epochs
    and over the epochs ending after ``after``); with a map, ``map_trials`` and the late-epoch
    means of ``mass_agent``, ``unheld_agent``, ``diff_agent`` (their difference), ``mass_fleet``,
    ``unheld_fleet``, ``diff_fleet``.
    """
    row: dict = {"trials": len(ms)}
    t = np.concatenate([m.first_detection_s for m in ms]) if ms else np.zeros(0)
    t = t[~np.isnan(t)]
    row["first_detection_median_s"] = float(np.median(t)) if t.size else math.nan
    row["never_found"] = float(np.mean(np.isinf(t))) if t.size else math.nan
    per_trial: dict[str, list[float]] = {"found_end": [], "held_all": [], "held_late": []}
    for m in ms:
        fin = np.flatnonzero(np.isfinite(m.frac_found))
        per_trial["found_end"].append(float(m.frac_found[fin[-1]]) if fin.size else math.nan)
        late = _late(m, after) & np.isfinite(m.frac_held)
        ok = np.isfinite(m.frac_held)
        per_trial["held_all"].append(float(np.mean(m.frac_held[ok])) if ok.any() else math.nan)
        per_trial["held_late"].append(float(np.mean(m.frac_held[late])) if late.any() else math.nan)
    for name in ("mass_agent", "mass_fleet"):
        side = name.split("_")[1]
        have = [m for m in ms if getattr(m, name) is not None and _late(m, after).any()]
        if not have:
            continue
        row["map_trials"] = max(row.get("map_trials", 0), len(have))
        for m in have:
            late = _late(m, after)
            mass = getattr(m, name)
            unheld = getattr(m, f"unheld_{side}")
            if side == "agent":
                mass, unheld = mass.mean(axis=1), unheld.mean(axis=1)
            per_trial.setdefault(f"mass_{side}", []).append(float(np.mean(mass[late])))
            per_trial.setdefault(f"unheld_{side}", []).append(float(np.mean(unheld[late])))
            per_trial.setdefault(f"diff_{side}", []).append(float(np.mean((mass - unheld)[late])))
    for name, values in per_trial.items():
        v = np.asarray(values, dtype=float)
        v = v[np.isfinite(v)]
        mean, half = mean_ci95(v) if v.size else (math.nan, math.nan)
        row[name], row[f"{name}_ci95"] = float(mean), float(half)
    return row


def search_rows(results: Results, after: float = CALIBRATION_AFTER) -> list[dict]:
    """One :func:`search_row` per policy (with ``policy``), canonical order."""
    return [{"policy": p, **search_row(policy_search(results, p), after)} for p in results.policies]


def _pct(mean: float, half: float) -> str:
    if math.isnan(mean):
        return "n/a"
    if math.isnan(half):
        return f"{100 * mean:.0f} %"
    return f"{100 * mean:.0f} ± {100 * half:.0f} %"


def _seconds(t: float) -> str:
    if math.isnan(t):
        return "n/a"
    return "never (inf)" if math.isinf(t) else f"{t:g} s"


def search_markdown(results: Results, after: float = CALIBRATION_AFTER) -> list[str]:
    """The report's search-and-discovery table, as Markdown lines with its definitions.

    When some trial has a search map, the table of its calibration follows.
    """
    rows = search_rows(results, after)
    lines = [
        "",
        "Search and discovery (held = within 10 m of some agent's confirmed track at the end of "
        "an epoch). Time to first detection = the end time of the first epoch at which a target "
        "is held: the median over trials and targets, a target never found counting as inf; "
        "never found = the fraction of (trial, target) pairs never held. Found = the fraction of "
        "the existing targets held at least once so far, at the last epoch; held = the fraction "
        f"of the existing targets held, mean over all epochs and over those ending after t = "
        f"{after:g} s; ± over trials. See docs/metrics.md.",
        "",
        "| policy | trials | median time to first detection | never found | found by the end "
        f"| targets held, all epochs | targets held, t > {after:g} s |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['policy']} | {r['trials']} | {_seconds(r['first_detection_median_s'])} | "
            f"{_pct(r['never_found'], math.nan)} | {_pct(r['found_end'], r['found_end_ci95'])} | "
            f"{_pct(r['held_all'], r['held_all_ci95'])} | "
            f"{_pct(r['held_late'], r['held_late_ci95'])} |"
        )
    mapped = [r for r in rows if r.get("map_trials")]
    if not mapped:
        return lines
    lines += [
        "",
        f"Search-map calibration, epochs ending after t = {after:g} s: Σλ, the map's expected "
        "number of targets nobody has found, against the true number of existing targets not "
        "held. Agents: each agent's own map against the targets its own confirmed tracks do not "
        "hold, mean over agents; fleet: the cellwise minimum of the agents' maps against the "
        "targets no agent holds. Σλ − unheld > 0: the map expects more undetected targets than "
        "there are. Means over epochs, ± over trials (those with a map).",
        "",
        "| policy | trials with a map | Σλ, agents | unheld, agents | Σλ − unheld, agents | "
        "Σλ, fleet | unheld, fleet | Σλ − unheld, fleet |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in mapped:
        cells = [
            format_ci(r.get(k, math.nan), r.get(f"{k}_ci95", math.nan))
            for k in (f"{q}_{s}" for s in ("agent", "fleet") for q in ("mass", "unheld", "diff"))
        ]
        lines.append(f"| {r['policy']} | {r['map_trials']} | " + " | ".join(cells) + " |")
    return lines
