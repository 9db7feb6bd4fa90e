"""``python -m jaxmtt.cli``: the same command line as ``python -m jaxmtt``."""

from __future__ import annotations

import sys

from jaxmtt.cli import main

if __name__ == "__main__":
    sys.exit(main())
