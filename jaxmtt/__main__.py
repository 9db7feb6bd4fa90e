"""``python -m jaxmtt``: the :mod:`jaxmtt.cli` command line."""

from __future__ import annotations

import sys

from jaxmtt.cli import main

if __name__ == "__main__":
    sys.exit(main())
