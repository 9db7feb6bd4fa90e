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


def out_path(what: str = "directory"):
    """The ``type=`` of an ``--out`` option: a path, refused when empty or blank.

    An empty ``--out`` would mean the current directory (``Path("")`` is ``.``), and a blank one
    a folder named by spaces: neither is what anyone types on purpose. argparse turns the
    refusal into ``argument --out: ...`` and exit status :data:`EXIT_INVALID`, before anything
    is read or compiled.

    Args:
        what: What the option names, ``"directory"`` or ``"file"`` (for the message).
    """
    hint = "; for the current directory give '.'" if what == "directory" else ""

    def parse(value: str) -> str:
        if not value.strip():
            raise argparse.ArgumentTypeError(
                f"{value!r} is {'blank' if value else 'empty'}: allowed is a {what} path "
                f"(a non-blank string){hint}"
            )
        return value

    return parse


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
