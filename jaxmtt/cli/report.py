"""``jaxmtt report DIR``: print the summary table of a results directory, write DIR/report.md.

The tables are :func:`jaxmtt.experiments.report.report_markdown` (one directory) and
:func:`jaxmtt.experiments.report.sweep_markdown` (a sweep's directory).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxmtt.cli.common import HelpFormatter, examples, out_path
from jaxmtt.experiments.report import (
    default_window,
    parse_window,
    report_markdown,
    sweep_markdown,
)
from jaxmtt.experiments.results import load_results
from jaxmtt.experiments.storage import write_bytes


def report_command(args: argparse.Namespace) -> int:
    """Handler of ``jaxmtt report``."""
    from jaxmtt.experiments.sweep import read_sweep

    window = "default" if args.window is None else parse_window(args.window)
    doc = read_sweep(args.dir)
    if doc is not None:
        if window == "default":  # the points share the scenario's name
            first = doc["points"][0]["dir"]
            window = default_window(load_results(Path(args.dir) / first).scenario)
        text = sweep_markdown(args.dir, doc, window)
        default_out = Path(args.dir) / "report.md"
    else:
        results = load_results(args.dir)
        if not results.policies:
            raise ValueError(f"{args.dir}: no finished trials to report")
        text = report_markdown(results, window)
        default_out = results.root / "report.md"
    out = Path(args.out) if args.out else default_out
    write_bytes(out, text.encode())
    print(text, end="")
    print(f"\nwrote {out}")
    return 0


def add_report_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``jaxmtt report``."""
    p = subparsers.add_parser(
        "report",
        help="print the summary table of a results directory and write DIR/report.md",
        description="Summarise a results directory (from `jaxmtt run --out DIR` or `jaxmtt "
        "merge`): per policy the mean fleet OSPA over all epochs and over a window (--window; "
        "the paper's scenarios: their hand-off window t = 15..35 s) with 95% "
        "confidence intervals, time per trial, per epoch and per decision, compile time, trials; "
        "GOSPA with its localisation / missed / false parts beside OSPA, label switches and "
        "fragmentations per trial; time to first detection, targets found and held, and with a "
        "search map its calibration (docs/metrics.md); then the total wall time, the machine and "
        "the JAX devices. Printed as Markdown and written to DIR/report.md.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt report runs/paper                   # prints, and writes runs/paper/report.md",
            "jaxmtt report runs/paper --out paper.md",
        ),
    )
    p.add_argument("dir", metavar="DIR", help="results directory")
    p.add_argument(
        "--out",
        type=out_path("file"),
        default=None,
        help="where to write the report (default: DIR/report.md)",
    )
    p.add_argument(
        "--window",
        default=None,
        metavar="T0,T1",
        help="OSPA window in seconds, or none (default: the scenario's own hand-off window: "
        "15,35 for parking and parking-authors, clipped to the trial; none for other scenarios). "
        "On a sweep's directory (jaxmtt run --sweep) the report is one row per point and policy",
    )
    p.set_defaults(handler=report_command)
