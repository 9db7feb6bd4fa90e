"""``jaxmtt export DIR``: the CSV files of :func:`jaxmtt.experiments.export.export_csv`."""

from __future__ import annotations

import argparse

from jaxmtt.cli.common import HelpFormatter, examples, out_path
from jaxmtt.experiments.export import export_csv


def export_command(args: argparse.Namespace) -> int:
    """Handler of ``jaxmtt export``."""
    policies = [p.strip() for p in args.policy.split(",") if p.strip()] if args.policy else None
    trials = None
    if args.trial is not None:
        try:
            trials = sorted({int(t) for t in args.trial.split(",") if t.strip()})
        except ValueError:
            raise ValueError(f"--trial {args.trial!r}: expected comma-separated indices") from None
    for path in export_csv(args.dir, args.out, policies=policies, trials=trials):
        print(path)
    return 0


def add_export_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``jaxmtt export``."""
    p = subparsers.add_parser(
        "export",
        help="write the truth, UAV paths and track tables of a results directory as CSV",
        description="Write three CSV files for other tools: truth.csv (every target at every "
        "sensing instant), uavs.csv (every UAV at every sensing instant) and tracks.csv (every "
        "non-empty track slot of every UAV at the end of each epoch: label, status, mean, "
        "position variances). One row per time, UAV (numbered from 1) and track. Columns: "
        "docs/metrics.md, 'Export'.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt export runs/paper                     # all policies and trials -> DIR/export",
            "jaxmtt export runs/paper --policy base --trial 0,1 --out csv",
        ),
    )
    p.add_argument("dir", metavar="DIR", help="results directory (from `jaxmtt run --out DIR`)")
    p.add_argument(
        "--out",
        type=out_path(),
        default=None,
        help="folder for the CSV files (default: DIR/export)",
    )
    p.add_argument(
        "--policy", default=None, help="comma-separated policies to export (default: all)"
    )
    p.add_argument(
        "--trial",
        default=None,
        metavar="K[,K...]",
        help="comma-separated trial indices to export (default: every finished trial)",
    )
    p.set_defaults(handler=export_command)
