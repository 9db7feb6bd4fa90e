r"""DE against the gradient optimiser in the closed loop (docs/results.md, "Gradients against DE").

The optimisers are three scenarios (``planner.optimizer`` differs), so their results live in
three directories: ``RUNS/<scenario>`` (DE, with the base policy), ``RUNS/<scenario>-gradient``
and ``RUNS/<scenario>-de-gradient`` (``docs/results/gradient_runs.sh`` runs them). Trial ``k``
has the same truth and the same first scans in every directory of one seed, so the differences
between the optimisers are paired by trial.

Usage::

    python docs/results/gradient_compare.py runs/gradient --out docs/results/gradient.md

Only library functions read the files (the metrics of ``jaxmtt report``); the per-trial metrics
and the interval format are ``fidelity_compare.py``'s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fidelity_compare import METRICS, _ci, _decision_ms, per_trial  # noqa: E402

from jaxmtt.experiments.results import load_results  # noqa: E402

SCENARIOS = ("parking", "forest")
PLANNERS = ("agent-by-agent", "nbo-agent-by-agent")
OPTIMIZERS = (("de", ""), ("gradient", "-gradient"), ("de+gradient", "-de-gradient"))


def main(argv=None) -> int:
    """Write the comparison tables of the runs under ``RUNS``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    lines = [
        "# Gradients against DE: the optimisers in the closed loop",
        "",
        f"Written by `python docs/results/gradient_compare.py runs/{args.runs.name} --out "
        f"docs/results/{args.out.name}` from the runs of `docs/results/gradient_runs.sh` (50 "
        "trials, seed 0). Fleet metrics (c = 40 m, p = 2, GOSPA alpha = 2), means and 95 % "
        "intervals over trials; held = the fraction of the epochs after t = 20 s in which every "
        "target is within 10 m of a confirmed track; decision = planning time per decision "
        "(trial time minus the base policy's, per epoch; medians over trials, 2 workers on the "
        "2-core CPU).",
        "",
    ]
    for name in SCENARIOS:
        runs = {opt: load_results(args.runs / f"{name}{suffix}") for opt, suffix in OPTIMIZERS}
        base_s = runs["de"].summary["policies"]["base"]["trial_s_median"]
        data = {(p, o): per_trial(r, p) for o, r in runs.items() for p in PLANNERS}
        base = per_trial(runs["de"], "base")
        lines += [
            f"## `{name}`",
            "",
            "| policy | optimizer | trials | OSPA (m) | GOSPA (m) | missed | false | "
            "held, t > 20 s | decision (ms) |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|",
            f"| base | - | {len(base['ospa'])} | {_ci(base['ospa'])} | {_ci(base['gospa'])} | "
            f"{_ci(base['missed'])} | {_ci(base['false'])} | {_ci(base['held'], 100, 0)} % | 0 |",
        ]
        for p in PLANNERS:
            for o, r in runs.items():
                d = data[(p, o)]
                lines.append(
                    f"| {p} | {o} | {len(d['ospa'])} | {_ci(d['ospa'])} | {_ci(d['gospa'])} | "
                    f"{_ci(d['missed'])} | {_ci(d['false'])} | {_ci(d['held'], 100, 0)} % | "
                    f"{_decision_ms(r, p, base_s):.0f} |"
                )
        lines += [
            "",
            "Paired differences against DE (same policy, same trials; negative Δ OSPA = better):",
            "",
            "| policy | optimizer | pairs | Δ OSPA (m) | Δ GOSPA (m) | Δ missed | "
            "Δ held (points) |",
            "|---|---|---:|---:|---:|---:|---:|",
        ]
        for p in PLANNERS:
            for o in ("gradient", "de+gradient"):
                a, b = data[(p, o)], data[(p, "de")]
                n = min(len(a["ospa"]), len(b["ospa"]))
                diff = {k: a[k][:n] - b[k][:n] for k in METRICS}
                lines.append(
                    f"| {p} | {o} | {n} | {_ci(diff['ospa'])} | {_ci(diff['gospa'])} | "
                    f"{_ci(diff['missed'])} | {_ci(diff['held'], 100, 1)} |"
                )
        lines.append("")
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
