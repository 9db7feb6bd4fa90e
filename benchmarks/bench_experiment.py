"""Wall time of the paper's whole experiment: 50 trials x 40 epochs x 4 policies.

Runs :func:`jaxmtt.experiments.run.run_experiment` (what ``jaxmtt run`` does) on the parking
scenario (``--scenario`` another built-in one; ``--policy`` other policies, ``all`` for every
built-in one: the follow-up paper's comparison of ``docs/results.md``) with ``--workers`` local
worker processes (default: one per core) and reports the wall time of the whole experiment,
compilation included, plus per policy the compile seconds (the longest in any worker; a load from
the persistent cache when another worker compiled it) and the median, p10 and p90 of the compute
seconds per trial. The trial files go to ``--results`` (default: a temporary directory, removed
afterwards), so the run doubles as the experiment of ``docs/results.md`` when it is given a
directory.

The persistent compilation cache is disabled unless ``--cache`` is given, so that the compile
seconds are real compiles (the workers still share one compile per policy through a private
cache in the results directory's temporary folder).

    python benchmarks/bench_experiment.py [--quick] [--workers W] [--results DIR]
        [--scenario NAME] [--policy P1,P2,...|all]
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

from _common import metadata, parser, print_table, stats, with_epochs, write_json

from jaxmtt.config.toml_io import load_scenario
from jaxmtt.experiments.executor import default_workers, enable_compilation_cache
from jaxmtt.experiments.results import read_timings
from jaxmtt.experiments.run import run_experiment
from jaxmtt.planning.policies import POLICY_NAMES

#: The paper's experiment (its fig. 3): the base policy, greedy and the two rollouts.
PAPER_POLICIES = ("base", "greedy", "agent-by-agent", "all-at-once")


def main() -> None:
    ap = parser("bench_experiment", __doc__, repeats=1)
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: cores)")
    ap.add_argument("--trials", type=int, default=None, help="trials (default 50; quick 2)")
    ap.add_argument("--epochs", type=int, default=None, help="epochs (default 40; quick 4)")
    ap.add_argument("--results", default=None, help="keep the trial files in this directory")
    ap.add_argument(
        "--scenario", default="parking", help="built-in scenario or TOML file (default: parking)"
    )
    ap.add_argument(
        "--policy",
        default=",".join(PAPER_POLICIES),
        help="comma-separated policies, or 'all' for every built-in one (default: the paper's "
        f"{', '.join(PAPER_POLICIES)}; --quick: base)",
    )
    ap.add_argument(
        "--cache",
        action="store_true",
        help="use the user's persistent compilation cache (JAXMTT_CACHE_DIR) instead of a "
        "fresh private one (then compile seconds may be cache loads)",
    )
    args = ap.parse_args()
    trials = args.trials or (2 if args.quick else 50)
    epochs = args.epochs or (4 if args.quick else 40)
    if args.quick:
        policies = ["base"]
    elif args.policy == "all":
        policies = list(POLICY_NAMES)
    else:
        policies = [p.strip() for p in args.policy.split(",") if p.strip()]
    workers = args.workers or (1 if args.quick else default_workers())
    scenario = with_epochs(load_scenario(args.scenario), epochs)

    scratch = Path(tempfile.mkdtemp(prefix="jaxmtt-bench-experiment-"))
    out = Path(args.results) if args.results else scratch / "results"
    if not args.cache:
        os.environ["JAXMTT_CACHE_DIR"] = str(scratch / "xla-cache")
    cache = enable_compilation_cache()
    try:
        t0 = time.perf_counter()
        summary = run_experiment(
            scenario, policies, trials=trials, seed=0, out=out, progress=False, workers=workers
        )
        wall = time.perf_counter() - t0
        timings = read_timings(out)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)

    per_policy = {}
    rows = []
    for p in policies:
        secs = list(timings.get(p, {}).get("trial_s", {}).values())
        s = stats(secs, "s") if secs else {}
        d = summary["policies"][p]
        per_policy[p] = {
            "trials": d["trials"],
            "resumed_trials": d["resumed_trials"],
            "compile_s": d["compile_s"],
            "trial": s,
            "ospa_overall_mean": d["ospa_overall_mean"],
        }
        rows.append([p, d["trials"], d["compile_s"], s.get("median_s", float("nan"))])
    print(f"{trials} trials x {epochs} epochs x {len(policies)} policies, {workers} workers")
    print_table(["policy", "trials", "compile s", "trial median s"], rows)
    print(f"whole experiment: {wall:.1f} s ({wall / 60:.2f} min) wall, compilation included")
    doc = metadata(
        "bench_experiment",
        args.quick,
        {
            "scenario": args.scenario,
            "trials": trials,
            "epochs": epochs,
            "policies": policies,
            "workers": workers,
            "compilation_cache": "user" if args.cache else "fresh private",
        },
    )
    doc["compilation_cache_dir"] = cache if args.cache else None
    doc["results"] = {"wall_s": wall, "policies": per_policy}
    write_json(doc, args.out)


if __name__ == "__main__":
    main()
