r"""Compare policies run in different results directories: search and track (docs/results.md).

Policies of different scenarios (with and without the undetected-target map) live in different
results directories (``jaxmtt merge`` refuses mixed configurations). Their trials are paired by
index: the truth and the forest of trial ``k`` come from ``trial_key(seed, k)``, the same in
every directory of one seed and one truth model, so per-trial differences are paired.

Usage::

    python docs/results/search_compare.py --out docs/results/search_swarm.md \\
        --figure docs/figures/search_swarm_held.png \\
        "base (no map)=runs/swarm:base" "base, map=runs/swarm-map:base" ...

Each argument is ``LABEL=DIR:POLICY``; the first is the reference of the paired differences
(``--reference LABEL`` picks another). Writes a Markdown table (means with 95 % intervals over
trials; paired differences against the reference with their 95 % intervals) and a figure of the
targets held and found over time. Only library functions read the files, so the numbers are
those of ``jaxmtt report`` on each directory.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from jaxmtt.experiments.results import load_results
from jaxmtt.experiments.search_report import metrics_series, policy_search
from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.metrics.search import SearchMetrics

AFTER = 20.0  #: the "held after t = 20 s" window of the issue and of docs/results.md


def per_trial(ms: list[SearchMetrics]) -> dict[str, np.ndarray]:
    """Per-trial figures: held after t = 20 s and found by the end."""
    late = [m.time_s > AFTER + 1e-9 for m in ms]
    held = np.array([np.nanmean(m.frac_held[w]) for m, w in zip(ms, late, strict=True)])
    found = np.array([m.frac_found[-1] for m in ms])
    return {"held": held, "found": found}


def _ci(x: np.ndarray, pct: bool) -> str:
    m, h = mean_ci95(np.asarray(x, float))
    scale = 100.0 if pct else 1.0
    unit = " %" if pct else ""
    if not math.isfinite(float(h)):
        return f"{scale * float(m):.1f}{unit}"
    return f"{scale * float(m):.1f} ± {scale * float(h):.1f}{unit}"


def _median_first(ms: list[SearchMetrics]) -> str:
    t = np.concatenate([m.first_detection_s[~np.isnan(m.first_detection_s)] for m in ms])
    med = float(np.median(t)) if t.size else math.nan
    return "never" if math.isinf(med) else f"{med:.0f} s"


def main(argv=None) -> int:
    """Read the runs, write the table (and the figure); returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=DIR:POLICY (the first: the reference)")
    ap.add_argument("--out", required=True, help="Markdown file to write")
    ap.add_argument("--figure", default=None, help="PNG of targets held/found over time")
    ap.add_argument("--reference", default=None, help="label of the paired differences' base")
    args = ap.parse_args(argv)
    runs = []
    for spec in args.runs:
        label, _, rest = spec.partition("=")
        folder, _, policy = rest.partition(":")  # a policy may be module:function
        if not label or not folder or not policy:
            ap.error(f"{spec!r}: expected LABEL=DIR:POLICY")
        res = load_results(folder)
        ms = policy_search(res, policy)
        runs.append((label, res, policy, ms))
    ref_label = args.reference or runs[0][0]
    ref = next((r for r in runs if r[0] == ref_label), None)
    if ref is None:
        ap.error(f"--reference {ref_label!r} is not one of the labels")
    ref_t = per_trial(ref[3])
    lines = [
        f"Targets held after t = {AFTER:g} s (fraction of the existing targets within 10 m of "
        "some UAV's confirmed track, mean over the epochs), found by the end, median time to "
        "first detection over (trial, target) pairs (never found = inf); mean ± 95 % interval "
        f"over trials; Δ = paired difference against `{ref_label}` (same trial indices).",
        "",
        "| policy | scenario | trials | held, t > 20 s | Δ held | found by the end | Δ found | "
        "median first detection |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, res, _policy, ms in runs:
        t = per_trial(ms)
        k = min(len(t["held"]), len(ref_t["held"]))
        dh = t["held"][:k] - ref_t["held"][:k]
        df = t["found"][:k] - ref_t["found"][:k]
        same = label == ref_label
        lines.append(
            f"| {label} | `{res.scenario.name}` | {len(ms)} | {_ci(t['held'], True)} | "
            f"{'—' if same else _ci(dh, True)} | {_ci(t['found'], True)} | "
            f"{'—' if same else _ci(df, True)} | {_median_first(ms)} |"
        )
    Path(args.out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        from jaxmtt.plots.search_figures import held_figure

        series = {label: metrics_series(ms, res.scenario.sim.epochs) for label, res, _, ms in runs}
        sim = runs[0][1].scenario.sim
        time_s = (np.arange(sim.epochs) + 1) * sim.period
        fig = held_figure(series, time_s)
        fig.savefig(args.figure, dpi=110, bbox_inches="tight")
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
