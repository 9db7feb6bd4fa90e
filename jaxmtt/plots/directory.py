"""The paper's figures and a trial GIF from a results directory: what ``jaxmtt plot DIR`` writes.

:func:`write_figures` does the work (its options on the command line: :mod:`jaxmtt.cli.plot`).
This module imports neither matplotlib nor JAX at import time (``jaxmtt --help`` stays fast);
:func:`write_figures` imports :mod:`jaxmtt.plots.figures`, which draws on
:class:`matplotlib.figure.Figure` objects with the Agg canvas (no display, no pyplot state).

Files written to ``out`` (default ``DIR/figures``), one per format for the figures:

* ``scenario.<fmt>``: the map, vegetation (with a forest: the chosen trial's circles), initial
  FoVs and the chosen trial's truth (fig. 1);
* ``trial_<policy>_<trial>.<fmt>``: the chosen trial (fig. 2; ``<policy>`` through
  :func:`file_stem`);
* ``ospa.<fmt>``: fleet OSPA over time of every policy in DIR (fig. 3);
* ``metrics.<fmt>``: OSPA beside GOSPA and its missed / false parts, every policy;
* ``ospa_uavs_<policy>.<fmt>``: the chosen policy's OSPA of each UAV's picture;
* ``held.<fmt>``: the fraction of the targets held and found over time, every policy;
* ``calibration.<fmt>`` (only when some trial has a search map): the map's ``Σ λ`` against the
  true number of targets not held, every policy with a map;
* ``search_map_<policy>_<trial>.<fmt>`` (only when the chosen trial has a search map): its map
  at four epoch ends, with UAVs, FoVs, tracks and targets;
* ``trial_<policy>_<trial>.gif``: the chosen trial, one frame per epoch (unless ``gif=False``,
  ``--no-gif``).

A sweep's directory (``jaxmtt run --sweep``) gets ``sweep.<fmt>`` instead: OSPA against the
swept values.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

#: Policies tried, in order, when ``--policy`` is not given (the best planner first).
DEFAULT_POLICY_ORDER = ("agent-by-agent", "all-at-once", "greedy", "base")

#: Figure formats ``--formats`` accepts (see :data:`jaxmtt.plots.figures.FORMATS`).
FORMAT_CHOICES = ("png", "pdf", "svg")

#: Resolution of the GIF frames (dpi); small so that a 40-epoch GIF writes in seconds.
GIF_DPI = 80

#: Frames (epochs) per second of the GIF.
GIF_FPS = 4.0

DPI_RANGE = (20, 1200)


def file_stem(policy: str) -> str:
    """A policy name in a file name: ``mypkg.policies:fly_east`` -> ``mypkg.policies_fly_east``.

    Characters other than letters, digits, ``.``, ``_`` and ``-`` become ``_`` (a custom policy's
    import path holds a ``:``, which some file systems refuse).
    """
    return re.sub(r"[^A-Za-z0-9._-]", "_", policy)


def parse_formats(text: str) -> list[str]:
    """``"png,pdf"`` -> ``["png", "pdf"]``.

    Raises:
        ValueError: Empty, or a format not in :data:`FORMAT_CHOICES` (the message names
            ``--formats``).
    """
    names = [f.strip().lower().lstrip(".") for f in text.split(",") if f.strip()]
    bad = [f for f in names if f not in FORMAT_CHOICES]
    if not names or bad:
        raise ValueError(
            f"--formats {text!r}: choose a comma-separated list of {', '.join(FORMAT_CHOICES)}"
        )
    return list(dict.fromkeys(names))


def choose_trial(results, policy: str | None, trial: int | None) -> tuple[str, int]:
    """The policy and trial drawn in the trial figure and the GIF.

    Args:
        results: A :class:`jaxmtt.experiments.results.Results`.
        policy: ``--policy`` (None: the first of :data:`DEFAULT_POLICY_ORDER` present, else the
            first policy in the directory).
        trial: ``--trial`` (None: trial 0, or the lowest finished trial if 0 is missing).

    Raises:
        ValueError: No finished trial, an unknown policy or a missing trial (the message names
            the option and the allowed values).
    """
    from jaxmtt.experiments.layout import trial_ranges

    have = results.policies
    if not have:
        raise ValueError(
            f"DIR {results.root}: no finished trials (write some with `jaxmtt run --out "
            f"{results.root}`)"
        )
    if policy is None:
        policy = next((p for p in DEFAULT_POLICY_ORDER if p in have), have[0])
    elif policy not in have:
        raise ValueError(
            f"--policy {policy!r}: DIR {results.root} has no trials of it; choose one of "
            f"{', '.join(have)}"
        )
    ids = results.trial_ids(policy)
    if trial is None:
        trial = 0 if 0 in ids else ids[0]
    elif trial not in ids:
        raise ValueError(
            f"--trial {trial}: policy {policy!r} has no trial {trial} in DIR {results.root}; "
            f"choose one of {trial_ranges(ids)}"
        )
    return policy, trial


def write_figures(
    root: str | Path,
    *,
    out: str | Path | None = None,
    policy: str | None = None,
    trial: int | None = None,
    formats: Sequence[str] = ("png", "pdf"),
    dpi: int = 150,
    gif: bool = True,
) -> None:
    """Validate, draw and write the figures of a results directory, printing each path written.

    Paths go to stdout as soon as each file is written; the GIF's progress and the time taken
    go to stderr.

    Args:
        root: The results directory (``jaxmtt run --out DIR``), or a sweep's directory (then
            only ``sweep.<fmt>`` is drawn).
        out: Folder for the files (default: ``root/figures``; created if missing).
        policy: Policy drawn in the trial figure and the GIF (:func:`choose_trial`).
        trial: Index of that trial (:func:`choose_trial`).
        formats: Figure formats out of :data:`FORMAT_CHOICES` (:func:`parse_formats` reads
            ``--formats``).
        dpi: Resolution of PNG figures, in :data:`DPI_RANGE` (the GIF uses :data:`GIF_DPI`).
        gif: Whether to write the animated GIF of the trial (the slowest part).

    Raises:
        ValueError: A ``dpi`` or ``trial`` out of range, a directory without results, an
            unknown policy or a missing trial (the message names the option).
    """
    from jaxmtt.experiments.results import load_results

    lo, hi = DPI_RANGE
    if not lo <= dpi <= hi:
        raise ValueError(f"--dpi {dpi}: allowed [{lo}, {hi}]")
    if trial is not None and trial < 0:
        raise ValueError(f"--trial {trial}: must be a trial index >= 0")
    root = Path(root)
    from jaxmtt.experiments.sweep import read_sweep

    doc = read_sweep(root)
    out = Path(out) if out else root / "figures"
    if doc is not None:
        _plot_sweep(root, doc, out, formats, dpi)
        return
    try:
        results = load_results(root)
    except ValueError as exc:
        raise ValueError(f"DIR: {exc}") from None
    policy, trial = choose_trial(results, policy, trial)

    from jaxmtt.plots import figures

    scenario = results.scenario
    arrays = results.trial(policy, trial)
    name = f"trial_{file_stem(policy)}_{trial:05d}"
    t0 = time.perf_counter()

    def done(paths: list[Path]) -> None:  # progress: every file as soon as it is written
        for path in paths:
            print(path, flush=True)

    fig = figures.scenario_figure(
        scenario, arrays["truth_pos"], arrays["truth_exists"], map_circles=arrays.get("map_circles")
    )
    done(figures.save_figure(fig, out / "scenario", formats, dpi=dpi))

    title = f"{policy}, trial {trial}: final fleet OSPA {float(arrays['ospa_fleet'][-1]):.1f} m"
    fig = figures.trial_figure(scenario, arrays, title=title)
    done(figures.save_figure(fig, out / name, formats, dpi=dpi))

    handoff = (15.0, 35.0) if scenario.name.startswith(("parking", "forest")) else None
    fig = figures.ospa_figure(results, handoff=handoff)
    done(figures.save_figure(fig, out / "ospa", formats, dpi=dpi))

    from jaxmtt.plots import metrics_figures

    fig = metrics_figures.metrics_figure(results, handoff=handoff)
    done(figures.save_figure(fig, out / "metrics", formats, dpi=dpi))
    fig = metrics_figures.agent_ospa_figure(results, policy, handoff=handoff)
    done(figures.save_figure(fig, out / f"ospa_uavs_{file_stem(policy)}", formats, dpi=dpi))
    _search_figures(results, arrays, policy, trial, out, formats, dpi, handoff, done)

    if gif:
        frames = scenario.sim.epochs
        print(
            f"writing the GIF: {frames} frames at {GIF_DPI} dpi (the slowest part; --no-gif "
            "skips it) ...",
            file=sys.stderr,
            flush=True,
        )
        t1 = time.perf_counter()
        gif = figures.animate_trial(
            scenario,
            arrays,
            out / f"{name}.gif",
            fps=GIF_FPS,
            dpi=GIF_DPI,
            title=f"{policy}, trial {trial}",
        )
        done([gif])
        print(f"GIF written in {time.perf_counter() - t1:.1f} s", file=sys.stderr)
    print(f"figures written in {time.perf_counter() - t0:.1f} s", file=sys.stderr)


def _search_figures(results, arrays, policy, trial, out, formats, dpi, handoff, done) -> None:
    """``held``, and with a search map ``calibration`` and ``search_map_<policy>_<trial>``."""
    import numpy as np

    from jaxmtt.experiments.search_report import search_series
    from jaxmtt.plots import figures, search_figures

    sc = results.scenario
    t = sc.sim.period * (np.arange(sc.sim.epochs) + 1)
    series = {p: search_series(results, p) for p in results.policies}
    fig = search_figures.held_figure(series, t, handoff=handoff)
    done(figures.save_figure(fig, out / "held", formats, dpi=dpi))
    if any(s["mass_agent"].shape[0] or s["mass_fleet"].shape[0] for s in series.values()):
        fig = search_figures.calibration_figure(series, t, handoff=handoff)
        done(figures.save_figure(fig, out / "calibration", formats, dpi=dpi))
    if "search_map" in arrays:
        fig = search_figures.search_snapshots_figure(
            arrays,
            extent=(*sc.map.x_range, *sc.map.y_range),
            fov=[a.sensor.fov for a in sc.agents],
            steps_per_epoch=sc.sim.steps_per_epoch,
            period=sc.sim.period,
            map_cfg=sc.map,
            title=f"{policy}, trial {trial}: search map of undetected targets (cellwise minimum "
            "over agents)",
        )
        stem = out / f"search_map_{file_stem(policy)}_{trial:05d}"
        done(figures.save_figure(fig, stem, formats, dpi=dpi))


def _plot_sweep(root: Path, doc: dict, out: Path, formats: Sequence[str], dpi: int) -> None:
    """A sweep's directory: ``out/sweep.<fmt>``, OSPA against the swept values."""
    from jaxmtt.experiments.report import sweep_rows
    from jaxmtt.plots import figures
    from jaxmtt.plots.sweep import sweep_figure

    keys = [a["key"] for a in doc["axes"]]
    fig = sweep_figure(sweep_rows(root, doc, None), keys)
    for path in figures.save_figure(fig, out / "sweep", formats, dpi=dpi):
        print(path)
    print(f"(per point: jaxmtt plot {root}/<point>)")
