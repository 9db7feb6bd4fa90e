"""Batch closed-loop experiments, what ``jaxmtt run`` does (its options: :mod:`jaxmtt.cli.run`).

For each policy the trial function ``simulate(key, trial)`` is jitted once (the scenario and the
policy are static), compiled ahead of time (the compile time is reported separately) and run for
every trial, in this process, in local worker processes or as Ray tasks
(:mod:`jaxmtt.experiments.executor`). Each finished trial is written atomically to
``OUT/trials/<policy>/<trial>.npz``, its SHA-256 recorded in ``OUT/manifest.jsonl`` first
(:mod:`jaxmtt.experiments.manifest`); ``OUT/summary.json`` collects per-epoch OSPA means with 95%
confidence half-widths, timings, the machine, the package version, the resolved configuration
and its hash; ``OUT/timings/<policy>.jsonl`` logs compute seconds per trial.

On a resume every existing trial file is checked: one that matches the manifest is kept; one
that does not (damaged, truncated, replaced), or that is not a regular file, is moved to
``OUT/damaged/`` and recomputed; one the manifest does not record (an older jaxmtt, a copy) is
decoded in full and kept (and recorded) only if it has exactly the arrays, shapes and dtypes of a
trial of this configuration.

Trial ``k`` of seed ``s`` uses the key ``fold_in(PRNGKey(s), k)``: the same command always gives
bit-identical trial files, whatever the backend, workers, batch size or sharding.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxmtt.experiments.executor import (
    TimeLimitExceeded,
    estimate_trial_bytes,
)
from jaxmtt.experiments.layout import ResultsDir
from jaxmtt.experiments.manifest import Manifest, is_regular_file, move_aside, rel_name
from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.experiments.storage import npz_bytes, write_bytes
from jaxmtt.utils.stderr_filter import stderr_is_tty

#: Most trials one run may ask for (trial indices are 32-bit integers in the compiled program).
TRIALS_MAX = 1_000_000

#: Largest experiment seed: keys come from 32 bits of the seed (``jax.random.PRNGKey``), so a
#: larger seed would silently repeat a smaller one.
SEED_MAX = 2**32 - 1

#: Most local worker processes (or Ray CPUs) and trials per compiled batch.
WORKERS_MAX = 1024
BATCH_MAX = 4096

#: Largest ``--max-hours`` (a year).
MAX_HOURS_MAX = 24 * 366.0

if TYPE_CHECKING:
    from jaxmtt.config import Scenario


def format_duration(seconds: float) -> str:
    """``42.0`` -> ``"42 s"``, ``390`` -> ``"6.5 min"``, ``7200`` -> ``"2.0 h"``; then days."""
    if not math.isfinite(seconds):
        return "?"
    if seconds < 90:
        return f"{seconds:.0f} s" if seconds >= 10 else f"{seconds:.1f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def format_bytes(n: float) -> str:
    """``61234`` -> ``"61 kB"`` (decimal units)."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


class Progress:
    """A minimal text progress display with ETA on stderr (no extra dependency).

    On a terminal it is a bar redrawn in place; otherwise (a log file, a notebook, CI) it prints
    plain lines, one every :attr:`every` seconds at most and one at the end (no carriage return).
    ``eta`` (when given) returns the estimated seconds left (:class:`Estimate`); without it the
    ETA is the mean time per finished item so far times the items left. ``label`` names what
    runs (the run sets it to the policy of the last finished trial).
    """

    every = 5.0

    def __init__(
        self,
        total: int,
        label: str,
        *,
        enabled: bool = True,
        width: int = 28,
        eta: Callable[[], float] | None = None,
    ):
        self.total, self.label, self.enabled, self.width = total, label, enabled, width
        self.eta = eta
        self.done = 0
        self.t0 = time.perf_counter()
        self._drawn = False
        self.tty = stderr_is_tty()
        self._last_line = -math.inf

    def update(self, n: int = 1) -> None:
        """Advance by ``n`` finished items and redraw."""
        self.done += n
        self.draw()

    def draw(self) -> None:
        """Redraw the bar, or print a plain line when due (nothing when disabled)."""
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self.t0
        frac = self.done / max(self.total, 1)
        if self.eta is not None:
            eta = self.eta()
        else:
            eta = elapsed / self.done * (self.total - self.done) if self.done else math.nan
        times = f"{format_duration(elapsed)} elapsed, ETA {format_duration(eta)}"
        if not self.tty:
            due = self.done >= self.total or now - self._last_line >= self.every
            if self.done and due:
                sys.stderr.write(f"{self.label}: {self.done}/{self.total} trials, {times}\n")
                sys.stderr.flush()
                self._last_line = now
            return
        bar = "#" * int(round(frac * self.width))
        sys.stderr.write(
            f"\r{self.label} [{bar:<{self.width}}] {self.done}/{self.total} {times}   "
        )
        self._drawn = self.done < self.total
        if not self._drawn:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def message(self, text: str) -> None:
        """Print a line on stderr above the bar (when enabled), then redraw the bar."""
        if not self.enabled:
            return
        if self._drawn:
            sys.stderr.write("\r\033[K")
        sys.stderr.write(text + "\n")
        self._drawn = False
        if self.tty and 0 < self.done < self.total:
            self.draw()
        sys.stderr.flush()


class Estimate:
    """Time left of a run, from the measured compute time of each policy's trials.

    A policy's trials are estimated at the median of its measured trial times; policies not
    measured yet count as 0, so :meth:`left_s` is a lower bound until every policy has one
    trial. Parallel workers divide the total.
    """

    def __init__(self, todo: dict[str, int], workers: int):
        self.left = dict(todo)
        self.times: dict[str, list[float]] = {p: [] for p in todo}
        self.workers = max(1, workers)

    def add(self, policy: str, seconds: Sequence[float]) -> None:
        """Record finished trials of ``policy`` and their compute seconds."""
        self.left[policy] -= len(seconds)
        self.times[policy].extend(seconds)

    def per_trial(self, policy: str) -> float:
        """Median compute seconds of ``policy``'s trials so far (nan if none)."""
        t = self.times[policy]
        return float(np.median(t)) if t else math.nan

    @property
    def complete(self) -> bool:
        """Whether every policy with trials left has a measured trial."""
        return all(self.times[p] or not n for p, n in self.left.items())

    def left_s(self) -> float:
        """Estimated seconds left (a lower bound until :attr:`complete`)."""
        total = sum(n * self.per_trial(p) for p, n in self.left.items() if n > 0 and self.times[p])
        lanes = min(self.workers, max(1, sum(self.left.values())))
        return total / lanes

    def eta(self) -> float:
        """Seconds left, or nan while some policy is unmeasured."""
        return self.left_s() if self.complete else math.nan


@dataclass
class PolicyRun:
    """What one policy's trials produced (in this run, or loaded from its directory).

    Attributes:
        policy: Policy name.
        trials: Trial indices, in order.
        ospa_fleet: Fleet OSPA ``[n_trials, E]``, rows in ``trials`` order.
        compile_s: Longest compile of the policy's trial function in any worker (0 if nothing
            was computed and none was recorded).
        trial_s: Compute seconds per trial index, where known.
        resumed: Trials loaded from finished files instead of computed.
    """

    policy: str
    trials: list[int]
    ospa_fleet: np.ndarray
    compile_s: float = 0.0
    trial_s: dict[int, float] = field(default_factory=dict)
    resumed: int = 0


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """``"k/n"`` (1 <= k <= n) -> ``(k, n)``; None stays None."""
    if text is None:
        return None
    try:
        k_s, n_s = text.split("/")
        k, n = int(k_s), int(n_s)
    except ValueError:
        raise ValueError(f"--shard {text!r}: expected k/n with integers 1 <= k <= n") from None
    if not (n >= 1 and 1 <= k <= n):
        raise ValueError(f"--shard {text!r}: expected k/n with 1 <= k <= n, got k={k}, n={n}")
    return k, n


def shard_trials(trials: int, shard: tuple[int, int] | None) -> list[int]:
    """The trial indices of shard ``k/n`` of ``range(trials)``: every n-th, starting at k-1."""
    if shard is None:
        return list(range(trials))
    k, n = shard
    return list(range(k - 1, trials, n))


def check_run_options(
    *,
    trials: int,
    seed: int,
    workers: int = 1,
    batch: int = 1,
    max_hours: float | None = None,
) -> None:
    """Validate the numeric options of a run (before anything is compiled).

    Raises:
        ValueError: An option is not an integer (a number for ``max_hours``) in its range; the
            message names the option and the range.
    """

    def integer(name: str, v: Any, lo: int, hi: int, why: str = "") -> None:
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
            raise ValueError(f"{name} {v!r}: allowed an integer in [{lo}, {hi}]{why}")

    integer("--trials", trials, 1, TRIALS_MAX)
    integer(
        "--seed",
        seed,
        0,
        SEED_MAX,
        " (trial keys come from 32 bits of the seed: a larger seed would repeat a smaller one)",
    )
    integer("--workers", workers, 1, WORKERS_MAX)
    integer("--batch", batch, 1, BATCH_MAX)
    if max_hours is not None:
        ok = isinstance(max_hours, int | float) and not isinstance(max_hours, bool)
        if not ok or not math.isfinite(max_hours) or not 0 < max_hours <= MAX_HOURS_MAX:
            raise ValueError(
                f"--max-hours {max_hours!r}: allowed a number in (0, {MAX_HOURS_MAX:g}]"
            )


class _Finished:
    """Checks the trial files already in an output directory (resume) and writes new ones."""

    def __init__(self, out: Path, scenario: Scenario, seed: int, warn: Callable[[str], None]):
        self.out, self.scenario, self.seed, self.warn = out, scenario, seed, warn
        self.layout = ResultsDir(out)
        self.manifest = Manifest(out, scenario.config_hash())
        self.moved: list[Path] = []

    def path(self, policy: str, k: int) -> Path:
        return self.layout.trial_path(policy, k)

    def clean_temporaries(self) -> None:
        """Remove our own partial writes; move anything else at a temporary name aside.

        Temporary names are ``.<name>.<random>.tmp`` (:func:`storage.write_bytes`); a regular
        file there is a write a kill interrupted, anything else (a folder, a link) is not ours.
        """
        folders = [self.out]
        tdir = self.layout.trials_dir
        if tdir.is_dir():
            folders += [p for p in tdir.iterdir() if p.is_dir() and not p.is_symlink()]
        for folder in folders:
            for entry in folder.iterdir():
                if not (entry.name.startswith(".") and entry.name.endswith(".tmp")):
                    continue
                if is_regular_file(entry):
                    entry.unlink()
                else:
                    dest = move_aside(self.out, entry)
                    self.moved.append(dest)
                    self.warn(f"{entry}: not a file, at a temporary name; moved to {dest}")

    def load(self, policy: str, k: int) -> np.ndarray | None:
        """The fleet OSPA of trial ``k`` if its file can be trusted, else None (recompute it).

        A file that cannot be trusted is moved to ``OUT/damaged/`` (with a warning naming it).
        """
        from jaxmtt.experiments.results import check_trial_file, read_npz

        path = self.path(policy, k)
        if not os.path.lexists(path):
            return None
        why, data = check_trial_file(self.out, self.manifest, path)
        epochs = self.scenario.sim.epochs
        if why is None:  # the bytes we wrote: trusted without decoding the rest
            try:
                row = read_npz(path, ("ospa_fleet",), data=data)["ospa_fleet"]
            except ValueError as exc:
                row, why = None, str(exc).removeprefix(f"{path}: ")
            if row is not None and row.shape == (epochs,):
                return row
            why = why or f"ospa_fleet has shape {list(row.shape)}, expected [{epochs}]"
        elif data is not None and why.startswith("not recorded"):
            why = self._adopt(policy, path, data)
            if why is None:
                return read_npz(path, ("ospa_fleet",), data=data)["ospa_fleet"]
        dest = move_aside(self.out, path)
        self.moved.append(dest)
        self.warn(f"{path}: {why}; moved to {dest}, recomputing the trial")
        return None

    def _adopt(self, policy: str, path: Path, data: bytes) -> str | None:
        """Check an unrecorded file in full; record it if it is a trial of this configuration."""
        from jaxmtt.experiments.executor import layout_problem, trial_layout
        from jaxmtt.experiments.results import read_npz

        try:
            arrays = read_npz(path, data=data)
        except ValueError as exc:
            return f"not recorded in the manifest, and {str(exc).removeprefix(f'{path}: ')}"
        problem = layout_problem(arrays, trial_layout(self.scenario, policy, self.seed))
        if problem is not None:
            return f"not recorded in the manifest, and {problem}"
        self.manifest.record(rel_name(self.out, path), data)
        self.warn(
            f"{path}: not recorded in the manifest; every array decodes and has this "
            "configuration's names, shapes and dtypes, so it is kept and recorded"
        )
        return None

    def save(self, policy: str, k: int, arrays: dict[str, np.ndarray]) -> int:
        """Write a trial file: its manifest line first, then the file (atomically).

        Returns:
            The file's size in bytes.
        """
        path = self.path(policy, k)
        data = npz_bytes(arrays)
        if os.path.lexists(path) and not is_regular_file(path):
            dest = move_aside(self.out, path)
            self.warn(f"{path}: not a file; moved to {dest}")
        self.manifest.record(rel_name(self.out, path), data)
        write_bytes(path, data)
        return len(data)


def machine_info() -> dict[str, Any]:
    """The machine and JAX devices of this process (for summaries and reports)."""
    import os
    import platform

    import jax

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(terse=True),
        "python": platform.python_version(),
        "jax_backend": jax.default_backend(),
        "devices": [getattr(d, "device_kind", str(d)) for d in jax.devices()],
    }


def summarize(
    scenario: Scenario,
    runs: Sequence[PolicyRun],
    *,
    seed: int,
    wall_s: float,
    execution: dict[str, Any] | None = None,
    machine: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``summary.json`` document of an experiment (also written by ``jaxmtt merge``)."""
    import jax

    import jaxmtt

    period = scenario.sim.period
    policies = {}
    for r in runs:
        n = len(r.trials)
        mean, half = mean_ci95(r.ospa_fleet, axis=0) if n else (np.array([]),) * 2
        times = [r.trial_s[k] for k in r.trials if k in r.trial_s]
        policies[r.policy] = {
            "trials": n,
            "trial_ids": list(r.trials),
            "time_s": [period * (e + 1) for e in range(scenario.sim.epochs)],
            "ospa_mean": [float(v) for v in mean],
            "ospa_ci95": [float(v) for v in half],
            "ospa_overall_mean": float(np.mean(r.ospa_fleet)) if n else float("nan"),
            "compile_s": r.compile_s,
            "run_s": float(np.sum(times)) if times else 0.0,
            "trial_s_median": float(np.median(times)) if times else float("nan"),
            "resumed_trials": r.resumed,
        }
    return {
        "jaxmtt_version": jaxmtt.__version__,
        "jax_version": jax.__version__,
        "device": str(jax.devices()[0]),
        "machine": machine or machine_info(),
        "execution": execution or {},
        "seed": seed,
        "scenario": scenario.name,
        "config_hash": scenario.config_hash(),
        "config": scenario.to_dict(resolved=True),
        "ospa": {"c": 40.0, "p": 2.0, "fleet": "mean over agents of per-agent OSPA"},
        "wall_s": wall_s,
        "policies": policies,
    }


def duplicate_policy(policies: Sequence[str]) -> str | None:
    """Why ``policies`` cannot be run side by side (a name given twice), or None.

    Each policy writes ``OUT/trials/<policy>/`` and one entry of the summary: a repeated name
    would run the same trials twice into the same files.
    """
    seen: set[str] = set()
    for p in policies:
        if p in seen:
            return f"policy {p!r} is given twice: allowed is each policy once"
        seen.add(p)
    return None


def run_experiment(
    scenario: Scenario,
    policies: Sequence[str],
    *,
    trials: int,
    seed: int,
    out: Path | None,
    progress: bool = True,
    force: bool = False,
    batch: int = 1,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    shard: tuple[int, int] | None = None,
    max_hours: float | None = None,
) -> dict[str, Any]:
    """Run ``trials`` trials of every policy; write the trial files and ``summary.json``.

    With an output directory, the run resumes: trials whose files exist and pass the checks are
    loaded, not recomputed (see the module doc); the others are computed. The directory records
    the configuration hash (``config.json``); a different configuration (scenario or seed) is
    refused unless ``force`` (then old trials are removed).

    Args:
        scenario: The scenario.
        policies: Policy names, each once (a repeated name is a ValueError).
        trials: Number of trials (indices ``0 .. trials-1``, or the shard's slice of them), in
            ``[1, TRIALS_MAX]``.
        seed: Experiment seed in ``[0, 2^32 - 1]``; trial ``k`` uses ``trial_key(seed, k)``.
        out: Output directory, or None to keep results in memory only.
        progress: Draw a progress bar on stderr, with the run's size first and time estimates
            once a trial of each policy has run.
        force: Replace results of another configuration in ``out``.
        batch: Trials per compiled (``vmap``-ed) call.
        workers: Local worker processes (``local``) or CPUs of a local Ray instance.
        backend: ``"local"`` or ``"ray"``.
        ray_address: Ray cluster address (``ray`` backend).
        shard: ``(k, n)``: run only the k-th of n disjoint slices of the trials.
        max_hours: Stop (raising :class:`TimeLimitExceeded`, finished trials saved) as soon as
            the run is estimated to take longer than this many hours in all, or has.

    Returns:
        The summary document (also written to ``out/summary.json``).
    """
    from jaxmtt.experiments.executor import BACKENDS, Chunk, check_batch, execute
    from jaxmtt.experiments.results import read_timings
    from jaxmtt.sim.closed_loop import cpu_emitters

    check_run_options(trials=trials, seed=seed, workers=workers, batch=batch, max_hours=max_hours)
    twice = duplicate_policy(policies)
    if twice is not None:
        raise ValueError(f"policies {list(policies)}: {twice}")
    if backend not in BACKENDS:
        raise ValueError(f"--backend {backend!r}: choose one of {list(BACKENDS)}")
    check_batch(batch)
    cpu_emitters()  # JAXMTT_CPU_EMITTERS, checked before anything is compiled
    ids = shard_trials(trials, shard)
    if not ids:
        raise ValueError(
            f"--shard {shard[0]}/{shard[1]} of {trials} trials holds no trial (shard k takes "
            f"trials k-1, k-1+n, ...): use at most {trials} shards"
        )
    t0 = time.perf_counter()
    run_id = f"{time.time():.6f}-{os.getpid()}"  # groups this run's compile entries
    bar = Progress(len(ids) * len(policies), "trials", enabled=progress)
    finished = None
    previous_wall = 0.0  # the wall time of the trials loaded (from the last summary)
    layout = ResultsDir(out) if out is not None else None
    if layout is not None:
        layout.claim(scenario, seed, force=force)
        previous_wall = _previous_wall(layout)
        finished = _Finished(out, scenario, seed, warn=_warn)
        finished.clean_temporaries()
    logged = read_timings(out) if out is not None else {}
    runs: dict[str, PolicyRun] = {}
    scores: dict[str, dict[int, np.ndarray]] = {}
    chunks = []
    todo_n: dict[str, int] = {}
    for p in policies:
        scores[p] = {}
        old = logged.get(p, {})
        runs[p] = PolicyRun(
            p,
            ids,
            np.zeros((0, scenario.sim.epochs)),
            compile_s=old.get("compile_s", 0.0),
            trial_s=dict(old.get("trial_s", {})),
        )
        todo = []
        for k in ids:
            done = None if finished is None else finished.load(p, k)
            if done is None:
                todo.append(k)
            else:  # resume: a finished trial is never recomputed
                scores[p][k] = done
                runs[p].resumed += 1
        todo_n[p] = len(todo)
        chunks += [Chunk(p, tuple(todo[i : i + batch])) for i in range(0, len(todo), batch)]
    estimate = Estimate(todo_n, workers)
    bar.eta = estimate.eta
    bar.message(run_size_line(scenario, policies, len(ids), sum(todo_n.values()), workers))
    memory_warning = _memory_warning(scenario, workers if sum(todo_n.values()) > 1 else 1)
    if memory_warning and sum(todo_n.values()):
        _warn(memory_warning)
    bar.update(sum(runs[p].resumed for p in policies))
    # Compile lines: all at once when workers compile the policies side by side; one before
    # each policy's first trial when the chunks run one after the other in this process.
    sequential = backend == "local" and (workers == 1 or len(chunks) <= 1)
    announce = [p for p in policies if todo_n[p]]
    for p in announce[:1] if sequential else announce:
        bar.message(_compile_line(scenario, p, seed, batch, 1 if sequential else workers))
    announce = announce[1:] if sequential else []
    limit_s = None if max_hours is None else max_hours * 3600.0
    fresh_compile: dict[str, float] = {}
    results = execute(
        scenario,
        seed,
        chunks,
        batch=batch,
        workers=workers,
        backend=backend,
        ray_address=ray_address,
        deadline=None if limit_s is None else t0 + limit_s,
    )
    try:
        for res in results:
            p = res.chunk.policy
            if res.compile_s:
                fresh_compile[p] = max(fresh_compile.get(p, 0.0), res.compile_s)
                if layout is not None:
                    entry = {"compile_s": res.compile_s, "pid": res.pid, "run": run_id}
                    layout.log_timing(p, entry)
            first = not estimate.times[p]
            bar.label = p
            size = 0
            for k, arrays, dt in zip(res.chunk.trials, res.arrays, res.trial_s, strict=True):
                if finished is not None:
                    size = finished.save(p, k, arrays)
                    entry = {"trial": k, "seconds": dt, "batch": batch, "pid": res.pid}
                    finished.layout.log_timing(p, entry)
                scores[p][k] = arrays["ospa_fleet"]
                runs[p].trial_s[k] = dt
            estimate.add(p, res.trial_s)
            if first:
                bar.message(_first_trial_line(p, res, size, estimate, todo_n[p]))
                if estimate.complete and len(policies) > 1:
                    left = estimate.left_s()
                    bar.message(f"estimated time left: {format_duration(left)}")
            bar.update(len(res.chunk.trials))
            if announce and not estimate.left[p]:
                nxt = announce.pop(0)
                bar.message(_compile_line(scenario, nxt, seed, batch, 1))
            if limit_s is not None:
                elapsed = time.perf_counter() - t0
                projected = elapsed + estimate.left_s()
                if elapsed > limit_s or projected > limit_s:
                    raise TimeLimitExceeded(_time_limit_message(max_hours, elapsed, projected))
    except BaseException as exc:
        results.close()  # stops the workers at once
        if finished is not None:
            with contextlib.suppress(OSError):  # the error in flight is the one to report
                finished.manifest.compact()
        if isinstance(exc, TimeLimitExceeded) and not str(exc).startswith("--max-hours"):
            elapsed = time.perf_counter() - t0  # the executor's deadline, between results
            msg = _time_limit_message(max_hours, elapsed, elapsed + estimate.left_s())
            raise TimeLimitExceeded(msg) from None
        raise
    if finished is not None:
        finished.manifest.compact()
    for p, c in fresh_compile.items():
        runs[p].compile_s = c
    for p in policies:
        runs[p].ospa_fleet = np.stack([scores[p][k] for k in ids])
    this_run = time.perf_counter() - t0
    loaded = sum(runs[p].resumed for p in policies)
    execution = {
        "backend": backend,
        "workers": workers,
        "batch": batch,
        "shard": None if shard is None else f"{shard[0]}/{shard[1]}",
        "trials_requested": trials,
        "wall_s_this_run": this_run,
        "trials_loaded": loaded,
    }
    summary = summarize(
        scenario,
        list(runs.values()),
        seed=seed,
        wall_s=this_run + (previous_wall if loaded else 0.0),
        execution=execution,
    )
    if layout is not None:
        layout.write_summary(summary)
    return summary


def _previous_wall(layout: ResultsDir) -> float:
    """``wall_s`` of the summary of an earlier run into the directory (0 if none or unreadable)."""
    import json

    try:
        w = json.loads(layout.summary_path.read_text()).get("wall_s", 0.0)
    except (OSError, ValueError, AttributeError):
        return 0.0
    ok = isinstance(w, int | float) and not isinstance(w, bool) and math.isfinite(w) and w >= 0
    return float(w) if ok else 0.0


def _warn(text: str) -> None:
    sys.stderr.write(f"warning: {text}\n")
    sys.stderr.flush()


def _memory_warning(scenario: Scenario, workers: int) -> str | None:
    """A warning when the trials computed at once would fill more than half the memory."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, OSError, ValueError):
        return None
    per = estimate_trial_bytes(scenario)
    if per * workers <= 0.5 * total:
        return None
    return (
        f"each trial's results take about {format_bytes(per)} in memory ({workers} at a time), "
        f"more than half of this machine's {format_bytes(total)}: the run may fail for lack of "
        "memory; use fewer sim.epochs, agents or track slots, or fewer --workers"
    )


def run_size_line(
    scenario: Scenario, policies: Sequence[str], n_trials: int, n_todo: int, workers: int
) -> str:
    """The line printed before a run: its size, what is left to compute, the memory per trial."""
    sim = scenario.sim
    total = n_trials * len(policies)
    done = total - n_todo
    per = estimate_trial_bytes(scenario)
    left = (f"{done} trials loaded, " if done else "") + f"{n_todo} to compute"
    return (
        f"run: {len(policies)} {'policy' if len(policies) == 1 else 'policies'} x {n_trials} "
        f"trials x {sim.epochs} epochs of {sim.steps_per_epoch} sensing steps = {total} trials "
        f"({left}); {scenario.n_agents} agents, {scenario.num_targets} targets, "
        f"{scenario.tracker.max_tracks} track slots; about {format_bytes(per)} per trial, "
        f"{format_bytes(per * n_todo)} to write at most; {workers} "
        f"{'worker' if workers == 1 else 'workers'}"
    )


def _compile_line(scenario: Scenario, policy: str, seed: int, batch: int, workers: int) -> str:
    """The line printed before a policy's trials: whether its program is compiled first."""
    from jaxmtt.experiments.executor import compiled_in_process

    if workers == 1 and compiled_in_process(scenario, policy, seed, batch):
        return f"{policy}: trial program already compiled in this process"
    return (
        f"{policy}: compiling the trial program (first time for this configuration; cached "
        "afterwards, also for edits of numbers only)"
    )


def _first_trial_line(policy: str, res, size: int, estimate: Estimate, todo: int) -> str:
    per = estimate.per_trial(policy)
    left = estimate.left.get(policy, 0)
    lanes = min(estimate.workers, max(1, left))
    parts = [f"{policy}: first trial {format_duration(per)}"]
    if res.compile_s:
        how = "loaded from the compilation cache in" if res.cache_loaded else "compiled in"
        parts = [
            f"{policy}: {how} {format_duration(res.compile_s)}; first trial {format_duration(per)}"
        ]
    if size:
        parts.append(f"{format_bytes(size)} per file")
    if left:
        parts.append(f"{left} more of {todo} in about {format_duration(left * per / lanes)}")
    return ", ".join(parts)


def _time_limit_message(max_hours: float, elapsed: float, projected: float) -> str:
    if elapsed > max_hours * 3600:
        what = f"the run has taken {format_duration(elapsed)}"
    else:
        what = (
            f"the run would take about {format_duration(projected)} in all (estimated from the "
            f"trials so far; {format_duration(elapsed)} elapsed)"
        )
    return (
        f"--max-hours {max_hours:g}: {what}, more than {format_duration(max_hours * 3600)}; "
        "stopped. Finished trials are saved: rerun the same command with a larger --max-hours "
        "(or more --workers) to go on"
    )


#: A run of at most this much work (trials, a planning policy's trial counting
#: :data:`PLANNER_WEIGHT`) runs in this process by default: a worker process costs about 4 s to
#: start (imports, tracing, loading the program from the cache), more than it saves on a few
#: base-policy trials (0.5 s each; measured on the 2-core CPU, 3 alternating runs each: the
#: default job 19.1 s median with 2 workers -> 15.3 s in this process with a cold cache,
#: 12.5 -> 11.2 s with a warm cache and one number edited; benchmarks/README.md).
SMALL_RUN = 12
#: How many base-policy trials a trial of a planning (or custom) policy counts for.
PLANNER_WEIGHT = 6


def small_run(policies: Sequence[str], trials: int, sweep_axes: int = 0) -> bool:
    """Whether the default ``--workers`` is 1 (this process): a small run without a sweep."""
    work = sum(trials * (1 if p == "base" else PLANNER_WEIGHT) for p in policies)
    return sweep_axes == 0 and work <= SMALL_RUN
