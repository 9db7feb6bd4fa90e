"""Reading a results directory written by ``jaxmtt run`` (or ``jaxmtt merge``).

The layout of a results directory (its paths, identity and timing log) is
:class:`jaxmtt.experiments.layout.ResultsDir`.

:func:`load_results` is the one reader used by ``jaxmtt plot``, ``jaxmtt report``,
``jaxmtt merge`` and ``jaxmtt verify`` and by the notebooks. By default it checks every trial file
against the manifest before returning, and every later read checks the bytes it decodes, so a
damaged file is named, never silently used.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxmtt.experiments.layout import ResultsDir, read_identity, trial_ranges
from jaxmtt.experiments.manifest import (
    DAMAGED_DIR,
    MANIFEST_NAME,
    TRIAL_FILE_RE,
    Manifest,
    is_regular_file,
    rel_name,
)

if TYPE_CHECKING:
    from jaxmtt.config import Scenario


def policy_order(names) -> list[str]:
    """Policies in the canonical order (base, greedy, agent-by-agent, all-at-once, others)."""
    from jaxmtt.planning.policies import POLICY_NAMES

    rank = {p: i for i, p in enumerate(POLICY_NAMES)}
    return sorted(set(names), key=lambda p: (rank.get(p, len(rank)), p))


@dataclass(frozen=True)
class Results:
    """A results directory: its scenario, seed, summary and trial files.

    Attributes:
        root: The directory.
        scenario: The scenario the trials were run on (rebuilt from ``config.json``).
        seed: The experiment seed.
        config_hash: The scenario's configuration hash.
        summary: The parsed ``summary.json`` (None when the directory has none yet).
        manifest: The directory's manifest; when set (the default of :func:`load_results`),
            every trial read is checked against it and a damaged file raises ``ValueError``.
    """

    root: Path
    scenario: Scenario
    seed: int
    config_hash: str
    summary: dict[str, Any] | None
    manifest: Manifest | None = field(default=None, compare=False, repr=False)

    @property
    def policies(self) -> list[str]:
        """Policies with at least one finished trial, in canonical order."""
        tdir = ResultsDir(self.root).trials_dir
        found = (
            [p.name for p in tdir.iterdir() if p.is_dir() and self.trial_ids(p.name)]
            if tdir.is_dir()
            else []
        )
        return policy_order(found)

    def trial_ids(self, policy: str) -> list[int]:
        """Sorted indices of the finished trials of ``policy`` (entries named ``<k>.npz``)."""
        pdir = ResultsDir(self.root).policy_dir(policy)
        if not pdir.is_dir():
            return []
        return sorted(int(p.name[:-4]) for p in pdir.iterdir() if TRIAL_FILE_RE.match(p.name))

    def trial_path(self, policy: str, trial: int) -> Path:
        """Path of one trial's file (which may not exist)."""
        return ResultsDir(self.root).trial_path(policy, trial)

    def trial(self, policy: str, trial: int) -> dict[str, np.ndarray]:
        """All arrays of one finished trial.

        Raises:
            ValueError: The trial has no file in this directory, or its file is damaged (it
                differs from the manifest or cannot be decoded).
        """
        path = self.trial_path(policy, trial)
        if not os.path.lexists(path):
            have = self.trial_ids(policy)
            raise ValueError(
                f"{self.root}: no trial {trial} of policy {policy!r} "
                f"(finished trials: {trial_ranges(have) or 'none'}; policies: {self.policies})"
            )
        return self._read(path)

    def arrays(
        self, policy: str, trial: int, names: tuple[str, ...], *, optional: tuple[str, ...] = ()
    ) -> dict[str, np.ndarray]:
        """Some arrays of one finished trial, checked like :meth:`trial` (only ``names`` decoded).

        ``optional`` names arrays that only some trial files hold (e.g. a search map's): those
        the file has are decoded too, the others are left out of the result.

        Raises:
            ValueError: The file is damaged or lacks one of ``names``.
        """
        return self._read(self.trial_path(policy, trial), names, optional)

    def _read(
        self, path: Path, names: tuple[str, ...] | None = None, optional: tuple[str, ...] = ()
    ) -> dict[str, np.ndarray]:
        if self.manifest is None:
            return read_npz(path, names, optional=optional)
        why, data = check_trial_file(self.root, self.manifest, path)
        if why is not None:
            raise ValueError(f"{path}: {why}; {recompute_hint(self.root)}")
        return read_npz(path, names, data=data, optional=optional)

    def ospa_fleet(self, policy: str) -> np.ndarray:
        """Fleet OSPA ``[n_trials, E]`` of every finished trial of ``policy`` (trial order).

        Raises:
            ValueError: A file is damaged, or its ``ospa_fleet`` is not ``[E]`` (the message
                names the file).
        """
        epochs = self.scenario.sim.epochs
        rows = []
        for k in self.trial_ids(policy):
            path = self.trial_path(policy, k)
            row = self._read(path, ("ospa_fleet",))["ospa_fleet"]
            if row.shape != (epochs,):
                raise ValueError(
                    f"{path}: ospa_fleet has shape {list(row.shape)} where the configuration has "
                    f"{epochs} epochs (expected [{epochs}]); {recompute_hint(self.root)}"
                )
            rows.append(row)
        return np.stack(rows) if rows else np.zeros((0, epochs))

    def verify(self) -> list[str]:
        """Every problem of the trial files, one line each naming the file (empty: all good).

        Each trial file must be a regular file whose size and SHA-256 are recorded in the
        manifest for this configuration.
        """
        manifest = self.manifest or Manifest(self.root, self.config_hash)
        problems = []
        for p in self.policies:
            for k in self.trial_ids(p):
                path = self.trial_path(p, k)
                why, _ = check_trial_file(self.root, manifest, path)
                if why is not None:
                    problems.append(f"{path}: {why}")
        return problems


def check_trial_file(root: Path, manifest: Manifest, path: Path) -> tuple[str | None, bytes | None]:
    """``(problem, bytes)`` of one trial file against the manifest (``problem`` None: it matches).

    The file is read once; the bytes are returned so that the caller decodes what it checked.
    """
    if not is_regular_file(path):
        return "not a regular file (a folder, a link or a device sits at a trial file's name)", None
    try:
        data = path.read_bytes()
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})", None
    return manifest.check(rel_name(root, path), data), data


def recompute_hint(root: Path) -> str:
    """How to repair a results directory whose trial files fail verification."""
    return (
        f"rerun `jaxmtt run` with the same configuration, seed, --policy and --trials into {root}: "
        f"it recomputes such files (moving them to {root / DAMAGED_DIR}/) and checks and records "
        f"files that are not in {MANIFEST_NAME}; `jaxmtt verify --record {root}` does the latter "
        "alone"
    )


def verification_error(root: Path, problems: list[str], *, limit: int = 20) -> ValueError:
    """The error of a directory whose trial files fail verification (every file named)."""
    shown = problems[:limit]
    more = len(problems) - len(shown)
    lines = [f"  {p}" for p in shown] + ([f"  ... and {more} more"] if more > 0 else [])
    n = len(problems)
    return ValueError(
        f"{root}: {n} trial file{'s' if n != 1 else ''} fail{'s' if n == 1 else ''} verification "
        f"against {root / MANIFEST_NAME}:\n" + "\n".join(lines) + f"\n{recompute_hint(root)}"
    )


#: What a damaged ``.npz`` can raise while being read.
NPZ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error)


def read_npz(
    path: Path,
    names: tuple[str, ...] | None = None,
    *,
    data: bytes | None = None,
    optional: tuple[str, ...] = (),
) -> dict[str, np.ndarray]:
    """The arrays of a trial file (all, or ``names``); ``data``: its bytes, already read.

    With ``names``, the ``optional`` arrays that the file holds are read too (a missing one is
    no error).

    Raises:
        ValueError: The file is missing, damaged or lacks one of ``names`` (the message names
            the file; rerunning ``jaxmtt run`` into its directory recomputes a damaged trial).
    """
    try:
        with np.load(io.BytesIO(data) if data is not None else path, allow_pickle=False) as z:
            missing = [k for k in names or () if k not in z.files]
            if missing:
                raise ValueError(
                    f"{path}: the trial file lacks the array(s) {', '.join(missing)} (it holds "
                    f"{', '.join(z.files) or 'none'}); delete it and rerun `jaxmtt run` into its "
                    "directory to recompute it"
                )
            if names is not None:
                names = (*names, *(k for k in optional if k in z.files and k not in names))
            return {k: np.asarray(z[k]) for k in (names or z.files)}
    except ValueError as exc:
        if str(exc).startswith(f"{path}: "):
            raise
        raise ValueError(
            f"{path}: unreadable trial file ({type(exc).__name__}: {exc}); delete it and rerun "
            "`jaxmtt run` into its directory to recompute it"
        ) from exc
    except NPZ_ERRORS as exc:
        raise ValueError(
            f"{path}: unreadable trial file ({type(exc).__name__}: {exc}); delete it and rerun "
            "`jaxmtt run` into its directory to recompute it"
        ) from exc


def load_results(root: str | Path, *, verify: bool = True) -> Results:
    """Open a results directory.

    Args:
        root: A directory written by ``jaxmtt run --out`` or ``jaxmtt merge --out``.
        verify: Check every trial file against the directory's manifest now (an error names
            every file that differs), and every later read against it too. ``False`` skips
            both (trial files are then only decoded).

    Returns:
        The :class:`Results` (trial files are read lazily).

    Raises:
        ValueError: ``root`` is not a results directory, or (``verify``) a trial file is not
            what the manifest records: missing from it, of another size or SHA-256, not a
            regular file.
    """
    from jaxmtt.config.toml_io import scenario_from_dict

    root = Path(root)
    ident = read_identity(root)
    scenario = scenario_from_dict(ident["config"], source=str(root / "config.json"))
    summary = None
    spath = ResultsDir(root).summary_path
    if spath.is_file():
        try:
            summary = json.loads(spath.read_bytes().decode("utf-8"))
        except (OSError, ValueError) as exc:
            raise ValueError(
                f"{spath}: unreadable summary ({exc}); delete it: it is derived from the trial "
                f"files, and `jaxmtt merge {root} --out {root}` rebuilds it"
            ) from exc
        if not isinstance(summary, dict):
            raise ValueError(
                f"{spath}: holds a JSON {type(summary).__name__}, not an object; delete it: it "
                f"is derived from the trial files, and `jaxmtt merge {root} --out {root}` rebuilds "
                "it"
            )
    config_hash = str(ident["config_hash"])
    results = Results(
        root=root,
        scenario=scenario,
        seed=int(ident["seed"]),
        config_hash=config_hash,
        summary=summary,
        manifest=Manifest(root, config_hash) if verify else None,
    )
    if verify:
        problems = results.verify()
        if problems:
            raise verification_error(root, problems)
    return results


def read_timings(root: str | Path | None) -> dict[str, dict[str, Any]]:
    """Per-policy timings logged in ``root/timings/<policy>.jsonl``.

    Each line is ``{"trial": k, "seconds": s, ...}`` or ``{"compile_s": s, ...}``. A line that is
    not JSON is skipped (a killed run leaves an unterminated last line, which the next append
    may extend); a JSON line with a wrong value is an error naming the file and line.

    Returns:
        ``{policy: {"trial_s": {trial: seconds}, "compile_s": seconds}}``; for a trial computed
        more than once the last entry wins. ``compile_s`` is the longest compile of the first
        run that compiled (the cold compile a new configuration costs; the workers of one run
        compile or load concurrently), ``compile_runs_s`` that of every run, in order.

    Raises:
        ValueError: A line holds a value that is not allowed (e.g. ``"seconds": null``), or a
            log cannot be read.
    """
    out: dict[str, dict[str, Any]] = {}
    if root is None:
        return out
    tdir = ResultsDir(root).timings_dir
    if not tdir.is_dir():
        return out
    for path in sorted(tdir.glob("*.jsonl")):
        trial_s: dict[int, float] = {}
        runs: dict[str, float] = {}
        try:
            text = path.read_bytes().decode("utf-8", errors="replace")
        except OSError as exc:
            why = exc.strerror or exc
            raise ValueError(f"{path}: cannot read the timing log ({why})") from None
        for line_no, line in enumerate(text.splitlines(), start=1):
            try:
                e = json.loads(line)
            except ValueError:
                continue
            if not isinstance(e, dict):
                continue
            where = f"{path} line {line_no}"
            if "trial" in e or "seconds" in e:
                k = _timing_value(where, e, "trial", integer=True)
                trial_s[k] = _timing_value(where, e, "seconds")
            if "compile_s" in e:
                run = str(e.get("run", ""))  # entries of older versions: one group
                c = _timing_value(where, e, "compile_s")
                runs[run] = max(runs.get(run, 0.0), c)
        compile_runs = list(runs.values())
        out[path.stem] = {
            "trial_s": trial_s,
            "compile_s": compile_runs[0] if compile_runs else 0.0,
            "compile_runs_s": compile_runs,
        }
    return out


def _timing_value(where: str, entry: dict, key: str, *, integer: bool = False) -> Any:
    from jaxmtt.config import show_value

    v = entry.get(key)
    ok = isinstance(v, int) if integer else isinstance(v, int | float)
    if isinstance(v, bool) or not ok or not math.isfinite(v) or v < 0:
        what = "a trial index, an integer >= 0" if integer else "a finite number of seconds >= 0"
        got = "missing" if key not in entry else f"= {show_value(v)}"
        raise ValueError(
            f"{where}: {key} {got}: expected {what}; timings are not results, so delete the line "
            "(or the whole log) and rerun"
        )
    return int(v) if integer else float(v)
