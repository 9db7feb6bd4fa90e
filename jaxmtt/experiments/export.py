"""Truth, UAV paths and track tables of a results directory as CSV (``jaxmtt export DIR``).

For other tools (Stone Soup, MATLAB, pandas, a spreadsheet). Three files, one row per
(policy, trial, time, ...), with a header line; times in seconds, positions in metres:

* ``truth.csv`` — ``policy, trial, time_s, target, exists, x, y, vx, vy``: every target at every
  sensing instant (``target`` from 1);
* ``uavs.csv`` — ``policy, trial, time_s, uav, x, y``: every UAV at every sensing instant
  (``uav`` from 1, as in the figures; UAV ``u`` is index ``u - 1`` in the arrays);
* ``tracks.csv`` — ``policy, trial, epoch, time_s, uav, slot, label, status, x, y, vx, vy,
  var_x, var_y, cov_xy``: every non-empty slot of every UAV's track table at the end of each
  epoch (``epoch`` from 1, ending at ``time_s = epoch * period``; ``status`` is ``tentative``
  or ``confirmed``; ``slot`` is the 0-based table index, ``label`` the fleet-unique track label).

A scenario with a random forest (``[map.forest]``) adds

* ``map.csv`` — ``policy, trial, circle, x, y, r``: the circles of each trial's own map
  (``circle`` from 1; the trial file's ``map_circles`` without its empty slots).

Numbers are written with 7 significant digits (the trial files are float32).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from jaxmtt.experiments.storage import write_bytes

_STATUS = {1: "tentative", 2: "confirmed"}

TRUTH_COLUMNS = ("policy", "trial", "time_s", "target", "exists", "x", "y", "vx", "vy")
UAV_COLUMNS = ("policy", "trial", "time_s", "uav", "x", "y")
MAP_COLUMNS = ("policy", "trial", "circle", "x", "y", "r")
TRACK_COLUMNS = (
    "policy", "trial", "epoch", "time_s", "uav", "slot", "label", "status",
    "x", "y", "vx", "vy", "var_x", "var_y", "cov_xy",
)  # fmt: skip


def _g(v: float) -> str:
    return f"{float(v):.7g}"


def map_rows(policy: str, trial: int, arrays: dict[str, np.ndarray]) -> list[list]:
    """The ``map.csv`` rows of one trial: its placed circles (none without ``map_circles``)."""
    circles = arrays.get("map_circles")
    if circles is None:
        return []
    placed = circles[circles[:, 2] > 0]
    return [[policy, trial, c + 1, *map(_g, row)] for c, row in enumerate(placed)]


def export_csv(
    root: str | Path,
    out: str | Path | None = None,
    *,
    policies: list[str] | None = None,
    trials: list[int] | None = None,
) -> list[Path]:
    """Write ``truth.csv``, ``uavs.csv`` and ``tracks.csv`` of a results directory.

    Args:
        root: A results directory (every trial file is checked against its manifest).
        out: Folder for the files (default: ``root/export``).
        policies: Policies to export (default: all with finished trials).
        trials: Trial indices to export (default: all finished ones of each policy).

    Returns:
        The paths written (a fourth, ``map.csv``, for a scenario with a random forest).

    Raises:
        ValueError: Not a results directory, a damaged file, or an unknown policy or trial.
    """
    from jaxmtt.experiments.layout import trial_ranges
    from jaxmtt.experiments.results import load_results

    results = load_results(root)
    names = policies or results.policies
    unknown = [p for p in names if p not in results.policies]
    if unknown:
        raise ValueError(
            f"--policy {','.join(unknown)}: not in {results.root} (choose from "
            f"{', '.join(results.policies) or 'none: no finished trials'})"
        )
    sim = results.scenario.sim
    dt, steps = sim.dt, sim.steps_per_epoch
    forest = getattr(results.scenario.map, "forest", None) is not None
    files = ("truth", "uavs", "tracks", "map") if forest else ("truth", "uavs", "tracks")
    bufs = {name: io.StringIO() for name in files}
    writers = {k: csv.writer(b, lineterminator="\n") for k, b in bufs.items()}
    writers["truth"].writerow(TRUTH_COLUMNS)
    writers["uavs"].writerow(UAV_COLUMNS)
    writers["tracks"].writerow(TRACK_COLUMNS)
    if forest:
        writers["map"].writerow(MAP_COLUMNS)
    for p in names:
        have = results.trial_ids(p)
        ids = have if trials is None else trials
        missing = [k for k in ids if k not in have]
        if missing:
            raise ValueError(
                f"--trial {trial_ranges(missing)}: policy {p!r} has no such trial in "
                f"{results.root} "
                f"(finished: {trial_ranges(have)})"
            )
        for k in ids:
            a = results.trial(p, k)
            if forest:
                writers["map"].writerows(map_rows(p, k, a))
            tp, tv, tx = a["truth_pos"], a["truth_vel"], a["truth_exists"]
            for s in range(tp.shape[0]):
                t = _g(s * dt)
                for j in range(tp.shape[1]):
                    writers["truth"].writerow(
                        [p, k, t, j + 1, int(tx[s, j]), *map(_g, tp[s, j]), *map(_g, tv[s, j])]
                    )
                for i in range(a["agent_pos"].shape[1]):
                    writers["uavs"].writerow([p, k, t, i + 1, *map(_g, a["agent_pos"][s, i])])
            mean, cov = a["tracks_mean"], a["tracks_cov"]
            status, label = a["tracks_status"], a["tracks_label"]
            for e, i, slot in zip(*np.nonzero(status > 0), strict=True):
                c = cov[e, i, slot]
                writers["tracks"].writerow(
                    [p, k, e + 1, _g((e + 1) * steps * dt), i + 1, slot, label[e, i, slot],
                     _STATUS.get(int(status[e, i, slot]), str(status[e, i, slot])),
                     *map(_g, mean[e, i, slot]), _g(c[0, 0]), _g(c[1, 1]), _g(c[0, 1])]
                )  # fmt: skip
    folder = Path(out) if out is not None else results.root / "export"
    paths = []
    for name, buf in bufs.items():
        path = folder / f"{name}.csv"
        write_bytes(path, buf.getvalue().encode())
        paths.append(path)
    return paths
