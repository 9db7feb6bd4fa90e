r"""The information fidelity against the tracker fidelity in the closed loop (docs/results.md).

The two fidelities are two scenarios (``planner.fidelity`` differs), so their results live in
different directories (``jaxmtt merge`` refuses mixed configurations): ``RUNS/<scenario>`` with
base, greedy, agent-by-agent and nbo-agent-by-agent on the information fidelity, and
``RUNS/<scenario>-tracker`` with agent-by-agent and nbo-agent-by-agent on the tracker fidelity
(``docs/results/fidelity_runs.sh`` runs them). Trial ``k`` has the same truth and the same first
scans in every directory of one seed (``trial_key(seed, k)``), so the differences between the
fidelities are paired by trial.

Usage::

    python docs/results/fidelity_compare.py runs/fidelity --out docs/results/fidelity.md

Writes one table per scenario (means with 95 % intervals over trials) and the paired
differences tracker minus information. Only library functions read the files (the numbers of
``jaxmtt report`` on each directory).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from jaxmtt.experiments.report import held_fractions
from jaxmtt.experiments.results import load_results
from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.experiments.tracking_report import policy_metrics

SCENARIOS = ("parking", "parking-clutter", "crossing")
INFO = ("base", "greedy", "agent-by-agent", "nbo-agent-by-agent")
PLANNERS = ("agent-by-agent", "nbo-agent-by-agent")
METRICS = ("ospa", "gospa", "localisation", "missed", "false", "switches", "held")


def per_trial(results, policy: str) -> dict[str, np.ndarray]:
    """Per-trial fleet metrics of one policy (the report's definitions)."""
    ms = policy_metrics(results, policy)
    out = {name: np.array([getattr(m, name).mean() for m in ms]) for name in METRICS[:5]}
    out["switches"] = np.array([m.switches.sum(axis=1).mean() for m in ms])
    out["held"] = held_fractions(results, policy)
    return out


def paired(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[int, dict]:
    """Per-trial differences ``a - b`` of every metric over the trials both have."""
    n = min(len(a["ospa"]), len(b["ospa"]))
    return n, {k: a[k][:n] - b[k][:n] for k in METRICS}


def _ci(x: np.ndarray, scale: float = 1.0, digits: int = 2) -> str:
    m, h = mean_ci95(np.asarray(x, float))
    if not math.isfinite(float(h)):
        return f"{scale * float(m):.{digits}f}"
    return f"{scale * float(m):.{digits}f} ± {scale * float(h):.{digits}f}"


def _decision_ms(results, policy: str, base_s: float) -> float:
    """Planning per decision: (trial time - the base policy's) / epochs, medians, in ms."""
    s = results.summary["policies"][policy]["trial_s_median"]
    return 1e3 * (s - base_s) / results.scenario.sim.epochs


def main(argv=None) -> int:
    """Write the comparison tables of the runs under ``RUNS``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    lines = [
        "# Association inside the plan: information against tracker fidelity",
        "",
        f"Written by `python docs/results/fidelity_compare.py runs/{args.runs.name} --out "
        f"docs/results/{args.out.name}` from the runs of `docs/results/fidelity_runs.sh` (50 "
        "trials, seed 0; the directories' own reports are `fidelity_<scenario>_report.md` "
        "here). Fleet metrics "
        "(c = 40 m, p = 2, GOSPA alpha = 2), means and 95 % intervals over trials; held = the "
        "fraction of the epochs after t = 20 s in which every target is within 10 m of a "
        "confirmed track; switches = label switches per trial; decision = planning time per "
        "decision (trial time minus the base policy's, per epoch; medians over trials, 2 "
        "workers on the 2-core CPU).",
        "",
    ]
    for name in SCENARIOS:
        info = load_results(args.runs / name)
        trk = load_results(args.runs / f"{name}-tracker")
        base_s = info.summary["policies"]["base"]["trial_s_median"]
        rows = [(p, "information", info) for p in INFO] + [(p, "tracker", trk) for p in PLANNERS]
        data = {(p, f): per_trial(r, p) for p, f, r in rows}
        lines += [
            f"## `{name}`",
            "",
            "| policy | fidelity | trials | OSPA (m) | GOSPA (m) | GOSPA loc (m) | missed | "
            "false | switches | held, t > 20 s | decision (ms) |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for p, f, r in rows:
            d = data[(p, f)]
            fid = "-" if p == "base" else f
            dec = "0" if p == "base" else f"{_decision_ms(r, p, base_s):.0f}"
            lines.append(
                f"| {p} | {fid} | {len(d['ospa'])} | {_ci(d['ospa'])} | {_ci(d['gospa'])} | "
                f"{_ci(d['localisation'])} | {_ci(d['missed'])} | {_ci(d['false'])} | "
                f"{_ci(d['switches'])} | {_ci(d['held'], 100, 0)} % | {dec} |"
            )
        lines += [
            "",
            "Paired differences, tracker minus information fidelity (same trials):",
            "",
            "| policy | pairs | Δ OSPA (m) | Δ GOSPA (m) | Δ missed | Δ false | Δ switches | "
            "Δ held (points) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for p in PLANNERS:
            n, diff = paired(data[(p, "tracker")], data[(p, "information")])
            lines.append(
                f"| {p} | {n} | {_ci(diff['ospa'])} | {_ci(diff['gospa'])} | "
                f"{_ci(diff['missed'])} | {_ci(diff['false'])} | {_ci(diff['switches'])} | "
                f"{_ci(diff['held'], 100, 1)} |"
            )
        lines.append("")
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
