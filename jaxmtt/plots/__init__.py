"""Figures of the paper (scenario, one trial, OSPA over time), a trial GIF, and ``jaxmtt plot``.

The figure functions live in :mod:`jaxmtt.plots.figures` and are re-exported here lazily, so that
importing :mod:`jaxmtt.plots` (or :mod:`jaxmtt.plots.directory`) does not import matplotlib.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "animate_trial",
    "fov_square",
    "ospa_figure",
    "save_figure",
    "scenario_figure",
    "trial_figure",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from jaxmtt.plots import figures

        return getattr(figures, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
