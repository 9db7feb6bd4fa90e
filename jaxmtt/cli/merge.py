"""``jaxmtt merge``: combine shard outputs into one directory (:mod:`jaxmtt.experiments.merge`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxmtt.cli.common import HelpFormatter, examples, out_path
from jaxmtt.experiments.layout import trial_ranges
from jaxmtt.experiments.merge import merge_results, missing_trials


def merge_command(args: argparse.Namespace) -> int:
    """Handler of ``jaxmtt merge``."""
    inputs = [Path(d) for d in args.dirs]
    summary = merge_results(inputs, Path(args.out))
    for p, d in summary["policies"].items():
        print(f"{p:>14}: {d['trials']} trials, mean OSPA {d['ospa_overall_mean']:.2f} m")
    for p, gap in missing_trials(summary).items():
        gaps = trial_ranges(gap)
        print(f"warning: {p}: trials {gaps} are missing (a shard not run or not merged)")
    print(f"wrote {Path(args.out) / 'summary.json'}")
    return 0


def add_merge_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``jaxmtt merge``."""
    p = subparsers.add_parser(
        "merge",
        help="combine shard outputs (jaxmtt run --shard k/n) into one results directory",
        description="Combine results directories of one configuration (e.g. the shards of "
        "`jaxmtt run --shard k/n --out DIR_k`) into --out: trial files and timing logs are "
        "copied and summary.json is rebuilt from all trials. Directories holding different "
        "configurations (scenario, epochs or seed) are refused, and so is a trial whose file "
        "differs between inputs. --out may be one of the inputs.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "# 4 shards of a job array, then one directory",
            "jaxmtt run --policy base,greedy --trials 100 --shard 1/4 --out runs/s1   # ... 4/4",
            "jaxmtt merge runs/s1 runs/s2 runs/s3 runs/s4 --out runs/all",
            "jaxmtt merge runs/all runs/more --out runs/all   # add trials to a directory",
        ),
    )
    p.add_argument("dirs", nargs="+", metavar="DIR", help="results directories to combine")
    p.add_argument("--out", type=out_path(), required=True, help="destination results directory")
    p.set_defaults(handler=merge_command)
