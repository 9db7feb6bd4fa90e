"""What the command modules share: the help formatter and the exit statuses.

Every sub-command passes ``formatter_class=HelpFormatter, epilog=examples(...)``: the description
is wrapped to the terminal as usual, the examples keep one command per line.
"""

from __future__ import annotations

import argparse

#: Exit status of a usage error, an invalid scenario or results that fail their checks.
EXIT_INVALID = 2

#: Exit status of a run stopped by ``jaxmtt run --max-hours`` (finished trials are saved).
EXIT_TIME_LIMIT = 3


class HelpFormatter(argparse.HelpFormatter):
    """``argparse``'s formatter, except that an ``examples:`` block is printed unwrapped."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("examples:"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def examples(*lines: str) -> str:
    """An epilog listing example command lines (``# ...`` lines are comments)."""
    return "examples:\n" + "\n".join(f"  {line}" for line in lines)


#: The built-in policies, for help texts (``jaxmtt --help`` imports no JAX, so not taken from
#: :data:`jaxmtt.planning.policies.POLICY_NAMES`; a test keeps the two equal).
POLICY_NAMES_HELP = (
    "base",
    "greedy",
    "agent-by-agent",
    "all-at-once",
    "independent",
    "nbo-agent-by-agent",
    "nbo-all-at-once",
    "nbo-independent",
)
