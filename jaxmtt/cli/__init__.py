"""Command line: ``jaxmtt <command> ...`` (also ``python -m jaxmtt`` / ``python -m jaxmtt.cli``).

Every parser and every ``argparse.Namespace`` of the package lives in this package, one module
per command (:mod:`.scenario`, :mod:`.run`, :mod:`.merge`, :mod:`.report`, :mod:`.plot`,
:mod:`.export`, :mod:`.verify`; :mod:`.common` holds the help formatter and the exit statuses).
Commands register themselves: each module's ``add_<name>_parser(subparsers)`` in :data:`COMMANDS`
adds one sub-command and sets its handler with ``set_defaults(handler=...)``; a handler takes the
parsed ``argparse.Namespace``, calls library functions of :mod:`jaxmtt.experiments` and
:mod:`jaxmtt.plots` with typed arguments and returns the exit status. To add a command, write a
module with its ``add_<name>_parser`` and append that to :data:`COMMANDS`. Import heavy modules
(JAX, matplotlib) inside the handler, never at the top of a command module: ``jaxmtt
scenario ...`` must start fast and does not import JAX.

Exit status: 0 on success; 2 on a usage error, an invalid scenario or results that fail their
checks (the message is printed as ``error: <message>`` on stderr, without a traceback); 3 when
``jaxmtt run --max-hours`` stopped a run (finished trials saved); 130 on Ctrl-C or SIGTERM.
Warnings (e.g. a scenario setting that its ``kind`` ignores, a damaged trial file that ``run``
recomputes) are printed as ``warning: <message>`` on stderr.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence

import jaxmtt
from jaxmtt.cli.common import EXIT_INVALID, HelpFormatter, examples
from jaxmtt.cli.export import add_export_parser
from jaxmtt.cli.merge import add_merge_parser
from jaxmtt.cli.plot import add_plot_parser
from jaxmtt.cli.report import add_report_parser
from jaxmtt.cli.run import add_run_parser
from jaxmtt.cli.scenario import add_scenario_parser
from jaxmtt.cli.verify import add_verify_parser
from jaxmtt.config import ScenarioError, ScenarioWarning

#: Sub-command registrars, in the order ``jaxmtt --help`` lists them.
COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_scenario_parser,
    add_run_parser,
    add_merge_parser,
    add_report_parser,
    add_plot_parser,
    add_export_parser,
    add_verify_parser,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxmtt`` argument parser with every registered command."""
    parser = argparse.ArgumentParser(
        prog="jaxmtt",
        description="Multi-agent sensor planning for multi-target tracking (consensus JPDA + "
        "multiagent rollout, Li, Krakow & Gopalswamy 2021) in JAX.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "jaxmtt run --policy base,greedy --trials 2 --epochs 10 --out runs/quick",
            "jaxmtt report runs/quick",
            "jaxmtt plot runs/quick",
            "jaxmtt <command> --help                     # options and examples of a command",
        ),
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"jaxmtt {jaxmtt.__version__}",
        help="print the version",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in COMMANDS:
        register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status.

    Args:
        argv: Arguments without the program name (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version or a usage error (argparse printed it)
        return exc.code if isinstance(exc.code, int) else EXIT_INVALID
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", ScenarioWarning)
            warnings.showwarning = _warning_printer(warnings.showwarning)
            return int(args.handler(args))
    except BrokenPipeError:  # e.g. `jaxmtt scenario show parking | head`: stop quietly
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except (ScenarioError, ValueError) as exc:  # bad input: a message, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INVALID
    except OSError as exc:  # e.g. --out is a file, a directory is not writable
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_INVALID


def _warning_printer(fallback: Callable) -> Callable:
    """A ``warnings.showwarning`` printing a :class:`ScenarioWarning` as one stderr line.

    The line reads ``warning: <message>``; other warnings go to ``fallback``.
    """

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        if not issubclass(category, ScenarioWarning):
            fallback(message, category, filename, lineno, file, line)
            return
        sys.stderr.write(f"warning: {message}\n")
        sys.stderr.flush()

    return show
