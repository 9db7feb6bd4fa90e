"""``jaxmtt verify DIR``: check trial files (:func:`jaxmtt.experiments.verify.verify_directory`)."""

from __future__ import annotations

import argparse

from jaxmtt.cli.common import HelpFormatter, examples
from jaxmtt.experiments.manifest import MANIFEST_NAME
from jaxmtt.experiments.verify import verify_directory


def verify_command(args: argparse.Namespace) -> int:
    """Handler of ``jaxmtt verify``."""
    ok, recorded = verify_directory(args.dir, record=args.record)
    for line in recorded:
        print(line)
    print(f"{args.dir}: {ok} trial file{'s' if ok != 1 else ''} match {MANIFEST_NAME}")
    return 0


def add_verify_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``jaxmtt verify``."""
    p = subparsers.add_parser(
        "verify",
        help="check every trial file of a results directory against its manifest",
        description="Check that every trial file of a results directory (from `jaxmtt run` or "
        "`jaxmtt merge`) is a regular file whose size and SHA-256 are recorded in "
        f"DIR/{MANIFEST_NAME}. Every file that differs is named, with exit status 2; rerunning "
        "`jaxmtt run` with the same settings into DIR recomputes them. `report`, `plot` and "
        "`merge` run the same check first.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt verify runs/paper",
            "jaxmtt verify --record runs/old           # adopt files an older jaxmtt wrote",
        ),
    )
    p.add_argument("dir", metavar="DIR", help="results directory")
    p.add_argument(
        "--record",
        action="store_true",
        help="also record trial files missing from the manifest (e.g. written by an older "
        "jaxmtt) once every array decodes and has the configuration's names, shapes and dtypes "
        "(this traces, but does not compile, each policy's trial function)",
    )
    p.set_defaults(handler=verify_command)
