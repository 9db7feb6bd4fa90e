"""Replayed ground truth: the one parser of the ``t,target,x,y`` CSV (plain numpy).

A scenario of ``truth.kind = "replay"`` reads its file once, when the configuration is built:
the validated :class:`ReplayData` (rows and the SHA-256 of the bytes they came from) is kept in
the :class:`~jaxmtt.config.TruthConfig`, and the truth generator builds the trajectories from it,
so the configuration's hash and the simulated truth always come from the same bytes.
"""

from __future__ import annotations

import csv
import hashlib
import math
import os
from typing import NamedTuple

import numpy as np

__all__ = ["REPLAY_COLUMNS", "ReplayData", "parse_replay", "read_replay_data"]


class ReplayData(NamedTuple):
    """A replayed ground truth read by :func:`read_replay_data` (rows in file order).

    Attributes:
        t: Times (s), ``[N]``.
        target: Target ids, ``[N]`` (integers).
        xy: Positions, ``[N, 2]`` (m).
        sha256: SHA-256 hex digest of the file's bytes.
    """

    t: np.ndarray
    target: np.ndarray
    xy: np.ndarray
    sha256: str

    @property
    def num_targets(self) -> int:
        """Number of distinct target ids."""
        return int(np.unique(self.target).size)


REPLAY_COLUMNS = ("t", "target", "x", "y")


def read_replay_data(path: str | os.PathLike) -> ReplayData:
    """Read and check a ground-truth CSV with header ``t,target,x,y`` (any order).

    The one replay parser (:class:`~jaxmtt.config.TruthConfig` and
    :func:`jaxmtt.world.truth.read_replay_csv` call it). Plain numpy, so that loading a scenario
    needs no JAX.
    Other columns are ignored; blank lines are skipped; each target needs >= 2 rows with
    distinct times.

    Args:
        path: The CSV file.

    Returns:
        The rows as arrays.

    Raises:
        ValueError: With a message naming the file and the problem (missing file, missing
            columns, a missing or non-numeric cell, a duplicate ``(t, target)`` row, a target with
            a single row, no rows).
    """
    name = os.fspath(path)
    try:
        return parse_replay(name)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def parse_replay(name: str) -> ReplayData:
    """Read a replay CSV; errors are ``ValueError`` without the file name (callers add it)."""
    try:
        with open(name, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise ValueError(
            "file not found (expected a CSV file with the columns t,target,x,y; a relative path "
            "is relative to the scenario file's folder)"
        ) from None
    except OSError as exc:
        raise ValueError(f"cannot read the file: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError("not a UTF-8 text file") from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None:
        raise ValueError("the file is empty: expected a header t,target,x,y")
    cols = [c.strip() for c in header]
    missing = [c for c in REPLAY_COLUMNS if c not in cols]
    dup = sorted({c for c in cols if c in REPLAY_COLUMNS and cols.count(c) > 1})
    if missing or dup:
        what = f"missing {', '.join(missing)}" if missing else f"repeated {', '.join(dup)}"
        raise ValueError(
            f"the header has columns {','.join(cols)} ({what}): expected the columns "
            "t,target,x,y in any order (other columns are ignored)"
        )
    idx = {c: cols.index(c) for c in REPLAY_COLUMNS}
    rows: list[tuple[float, int, float, float]] = []
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        vals = {}
        for c in REPLAY_COLUMNS:
            cell = row[idx[c]].strip() if idx[c] < len(row) else ""
            if not cell:
                raise ValueError(f"line {line_no}: missing value in column {c}")
            try:
                v = float(cell)
            except ValueError:
                raise ValueError(f"line {line_no}: column {c} = {cell!r} is not a number") from None
            if not math.isfinite(v):
                raise ValueError(f"line {line_no}: column {c} = {cell!r} is not finite")
            vals[c] = v
        if vals["target"] != int(vals["target"]) or vals["target"] < 0:
            cell = row[idx["target"]].strip()
            raise ValueError(f"line {line_no}: target = {cell!r} must be an integer id >= 0")
        if vals["t"] < 0:
            raise ValueError(f"line {line_no}: t = {vals['t']!r} must be >= 0")
        rows.append((vals["t"], int(vals["target"]), vals["x"], vals["y"]))
    if not rows:
        raise ValueError(
            "the file has a header but no data rows (each target needs >= 2 rows t,target,x,y)"
        )
    t = np.array([r[0] for r in rows])
    target = np.array([r[1] for r in rows], dtype=np.int64)
    xy = np.array([(r[2], r[3]) for r in rows])
    seen = set()
    for ti, ki in zip(t.tolist(), target.tolist(), strict=True):
        if (ti, ki) in seen:
            raise ValueError(
                f"duplicate row for target {ki} at t = {ti!r} (each target may have one row per "
                "time)"
            )
        seen.add((ti, ki))
    ids, counts = np.unique(target, return_counts=True)
    if np.any(counts < 2):
        k = int(ids[np.argmin(counts)])
        raise ValueError(f"target {k} has only 1 row (each target needs >= 2 time stamps)")
    return ReplayData(t=t, target=target, xy=xy, sha256=hashlib.sha256(raw).hexdigest())
