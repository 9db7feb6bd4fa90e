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

from fidelity_compare import _ci, _decision_ms, paired, per_trial  # noqa: E402

from jaxmtt.experiments.results import load_results  # noqa: E402

PLANNERS = ("agent-by-agent", "nbo-agent-by-agent")
OPTIMIZERS = (("de", ""), ("gradient", "-gradient"), ("de+gradient", "-de-gradient"))
#: scenario -> (planners, optimizers, whether its DE directory has the base policy); the swarm
#: (20 trials, ``SWARM=1``) has agent-by-agent only; a directory not run is left out
SCENARIOS = {
    "parking": (PLANNERS, OPTIMIZERS, True),
    "forest": (PLANNERS, OPTIMIZERS, True),
    "swarm": (PLANNERS[:1], OPTIMIZERS, False),
}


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
        f"docs/results/{args.out.name}` from the runs of `SWARM=1 bash "
        "docs/results/gradient_runs.sh` (50 trials, the swarm 20, seed 0). Fleet metrics (c = "
        "40 m, p = 2, GOSPA alpha = 2), means and 95 % intervals over trials; held = the "
        "fraction of the epochs after t = 20 s in which every target is within 10 m of a "
        "confirmed track; decision = planning time per decision "
        "(trial time minus the base policy's, per epoch; medians over trials, 2 workers on the "
        "2-core CPU; '-' where the directory has no base policy); trial = median seconds per "
        "trial.",
        "",
    ]
    for name, (planners, optimizers, has_base) in SCENARIOS.items():
        # an optimiser whose directory was not run is left out (the swarm's are 20-30 min each)
        optimizers = [(o, x) for o, x in optimizers if (args.runs / f"{name}{x}").is_dir()]
        runs = {opt: load_results(args.runs / f"{name}{suffix}") for opt, suffix in optimizers}
        data = {(p, o): per_trial(r, p) for o, r in runs.items() for p in planners}
        lines += [
            f"## `{name}`",
            "",
            "| policy | optimizer | trials | OSPA (m) | GOSPA (m) | missed | false | "
            "held, t > 20 s | decision (ms) | trial (s) |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
        ]
        base_s = None
        if has_base:
            base_s = runs["de"].summary["policies"]["base"]["trial_s_median"]
            b = per_trial(runs["de"], "base")
            lines.append(
                f"| base | - | {len(b['ospa'])} | {_ci(b['ospa'])} | {_ci(b['gospa'])} | "
                f"{_ci(b['missed'])} | {_ci(b['false'])} | {_ci(b['held'], 100, 0)} % | 0 | "
                f"{base_s:.2f} |"
            )
        for p in planners:
            for o, r in runs.items():
                d = data[(p, o)]
                dec = "-" if base_s is None else f"{_decision_ms(r, p, base_s):.0f}"
                trial_s = r.summary["policies"][p]["trial_s_median"]
                lines.append(
                    f"| {p} | {o} | {len(d['ospa'])} | {_ci(d['ospa'])} | {_ci(d['gospa'])} | "
                    f"{_ci(d['missed'])} | {_ci(d['false'])} | {_ci(d['held'], 100, 0)} % | "
                    f"{dec} | {trial_s:.2f} |"
                )
        lines += [
            "",
            "Paired differences against DE (same policy, same trials; negative Δ OSPA = better):",
            "",
            "| policy | optimizer | pairs | Δ OSPA (m) | Δ GOSPA (m) | Δ missed | "
            "Δ held (points) |",
            "|---|---|---:|---:|---:|---:|---:|",
        ]
        for p in planners:
            for o, _ in optimizers[1:]:
                n, diff = paired(data[(p, o)], data[(p, "de")])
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
