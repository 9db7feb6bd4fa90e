"""Batch closed-loop experiments: ``jaxmtt run``.

For each policy the trial function ``simulate(key, trial)`` is jitted once (the scenario and the
policy are static), compiled ahead of time (the compile time is reported separately) and run for
every trial. Each finished trial is written atomically to ``OUT/trials/<policy>/<trial>.npz``;
``OUT/summary.json`` collects per-epoch OSPA means with 95% confidence half-widths, timings, the
package version, the resolved configuration and its hash.

Trial ``k`` of seed ``s`` uses the key ``fold_in(PRNGKey(s), k)``: the same command always gives
bit-identical trial files.
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.experiments.storage import save_npz, write_json

if TYPE_CHECKING:
    from jaxmtt.config import Scenario
    from jaxmtt.sim.closed_loop import TrialResult


def result_arrays(res: TrialResult) -> dict[str, np.ndarray]:
    """Flatten a trial's arrays into named numpy arrays (the npz layout)."""
    out = {
        "truth_pos": res.truth.pos,
        "truth_vel": res.truth.vel,
        "truth_exists": res.truth.exists,
        "agent_pos": res.agent_pos,
        "agent_theta": res.agent_theta,
        "control": res.control,
        "ospa": res.ospa,
        "ospa_fleet": res.ospa_fleet,
        "n_confirmed": res.n_confirmed,
    }
    for name, arr in res.tables._asdict().items():
        out[f"tracks_{name}"] = arr
    return {k: np.asarray(v) for k, v in out.items()}


class Progress:
    """A minimal text progress bar with ETA on stderr (no extra dependency)."""

    def __init__(self, total: int, label: str, *, enabled: bool = True, width: int = 28):
        self.total, self.label, self.enabled, self.width = total, label, enabled, width
        self.done = 0
        self.t0 = time.perf_counter()

    def update(self, n: int = 1) -> None:
        """Advance by ``n`` finished items and redraw."""
        self.done += n
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        frac = self.done / max(self.total, 1)
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        bar = "#" * int(round(frac * self.width))
        sys.stderr.write(
            f"\r{self.label} [{bar:<{self.width}}] {self.done}/{self.total} "
            f"{elapsed:6.1f}s elapsed, ETA {eta:6.1f}s"
        )
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


@dataclass
class PolicyRun:
    """What one policy's trials produced."""

    policy: str
    trials: list[int]
    ospa_fleet: np.ndarray  # [n_trials, E]
    compile_s: float
    run_s: float
    per_trial_s: list[float] = field(default_factory=list)
    resumed: int = 0


@functools.lru_cache(maxsize=32)
def trial_function(scenario: Scenario, policy: str, seed: int) -> Callable:
    """The jitted ``(key, trial) -> TrialResult`` of one policy (compiled on first use).

    Cached per ``(scenario, policy, seed)`` (all hashable), so repeated runs in one process (a
    notebook, a test) reuse the compiled function.
    """
    import jax

    from jaxmtt.planning.policies import make_policy
    from jaxmtt.sim.closed_loop import simulate

    decide = make_policy(policy, scenario)

    def run(key, trial):
        return simulate(key, scenario, decide, trial=trial, seed=seed)

    return jax.jit(run)


def run_policy(
    scenario: Scenario,
    policy: str,
    trials: Sequence[int],
    *,
    seed: int,
    out: Path | None,
    progress: bool = True,
) -> PolicyRun:
    """Run (and save) the given trials of one policy."""
    import jax
    import jax.numpy as jnp

    from jaxmtt.sim.closed_loop import trial_key

    bar = Progress(len(trials), f"{policy:>14}", enabled=progress)
    scores, per_trial = [], []
    compiled, compile_s, resumed = None, 0.0, 0
    t_run = time.perf_counter()
    for k in trials:
        path = None if out is None else out / "trials" / policy / f"{k:05d}.npz"
        done = _load_finished(path)
        if done is not None:  # resume: a finished trial is never recomputed
            scores.append(done)
            resumed += 1
            bar.update()
            continue
        if compiled is None:  # compile only when there is something to run
            fn = trial_function(scenario, policy, seed)
            t0 = time.perf_counter()
            compiled = fn.lower(trial_key(seed, 0), jnp.int32(0)).compile()
            compile_s = time.perf_counter() - t0
            t_run = time.perf_counter()
        t1 = time.perf_counter()
        res = compiled(trial_key(seed, k), jnp.int32(k))
        res = jax.block_until_ready(res)
        per_trial.append(time.perf_counter() - t1)
        arrays = result_arrays(res)
        scores.append(arrays["ospa_fleet"])
        if path is not None:
            save_npz(path, arrays)
        bar.update()
    return PolicyRun(
        policy=policy,
        trials=list(trials),
        ospa_fleet=np.stack(scores) if scores else np.zeros((0, scenario.sim.epochs)),
        compile_s=compile_s,
        run_s=time.perf_counter() - t_run,
        per_trial_s=per_trial,
        resumed=resumed,
    )


def _load_finished(path: Path | None) -> np.ndarray | None:
    """The fleet OSPA of a finished trial file, or None if there is none (or it is unreadable).

    Files are written atomically (temporary name, then rename), so a file under its final name
    is complete; an unreadable one (e.g. a disk error) is recomputed rather than trusted.
    """
    if path is None or not path.exists():
        return None
    try:
        with np.load(path) as z:
            return np.asarray(z["ospa_fleet"])
    except (OSError, ValueError, KeyError, EOFError):
        return None


def summarize(
    scenario: Scenario, runs: Sequence[PolicyRun], *, seed: int, wall_s: float
) -> dict[str, Any]:
    """The ``summary.json`` document of an experiment."""
    import jax

    from jaxmtt.cli import _version

    period = scenario.sim.dt * scenario.sim.steps_per_epoch
    policies = {}
    for r in runs:
        mean, half = mean_ci95(r.ospa_fleet, axis=0) if len(r.trials) else (np.array([]),) * 2
        policies[r.policy] = {
            "trials": len(r.trials),
            "time_s": [period * (e + 1) for e in range(scenario.sim.epochs)],
            "ospa_mean": [float(v) for v in mean],
            "ospa_ci95": [float(v) for v in half],
            "ospa_overall_mean": float(np.mean(r.ospa_fleet)) if len(r.trials) else float("nan"),
            "compile_s": r.compile_s,
            "run_s": r.run_s,
            "trial_s_median": float(np.median(r.per_trial_s)) if r.per_trial_s else float("nan"),
            "resumed_trials": r.resumed,
        }
    return {
        "jaxmtt_version": _version(),
        "jax_version": jax.__version__,
        "device": str(jax.devices()[0]),
        "seed": seed,
        "scenario": scenario.name,
        "config_hash": scenario.config_hash(),
        "config": scenario.to_dict(resolved=True),
        "ospa": {"c": 40.0, "p": 2.0, "fleet": "mean over agents of per-agent OSPA"},
        "wall_s": wall_s,
        "policies": policies,
    }


def run_experiment(
    scenario: Scenario,
    policies: Sequence[str],
    *,
    trials: int,
    seed: int,
    out: Path | None,
    progress: bool = True,
    force: bool = False,
) -> dict[str, Any]:
    """Run ``trials`` trials of every policy; write the trial files and ``summary.json``.

    With an output directory, the run resumes: trials whose files exist are loaded, not
    recomputed. The directory records the configuration hash (``config.json``); a different
    configuration (scenario or seed) is refused unless ``force`` (then old trials are removed).
    """
    if out is not None:
        _claim_directory(out, scenario, seed, force=force)
    t0 = time.perf_counter()
    runs = [
        run_policy(scenario, p, list(range(trials)), seed=seed, out=out, progress=progress)
        for p in policies
    ]
    summary = summarize(scenario, runs, seed=seed, wall_s=time.perf_counter() - t0)
    if out is not None:
        write_json(out / "summary.json", summary)
    return summary


def _claim_directory(out: Path, scenario: Scenario, seed: int, *, force: bool) -> None:
    """Record (or check) the configuration an output directory belongs to."""
    import json
    import shutil

    ident = {"config_hash": scenario.config_hash(), "seed": seed}
    path = out / "config.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
            old_ident = {"config_hash": old.get("config_hash"), "seed": old.get("seed")}
        except (OSError, ValueError):
            old_ident = None
        if old_ident != ident:
            if not force:
                raise ValueError(
                    f"--out {out}: the directory holds results of a different configuration "
                    f"({old_ident}, now {ident}); use another directory or --force to replace them"
                )
            shutil.rmtree(out / "trials", ignore_errors=True)
    write_json(path, {**ident, "config": scenario.to_dict(resolved=True)})


def _parse_policies(text: str) -> list[str]:
    from jaxmtt.planning.policies import POLICY_NAMES

    names = [p.strip() for p in text.split(",") if p.strip()]
    bad = [p for p in names if p not in POLICY_NAMES]
    if not names or bad:
        raise ValueError(
            f"--policy {text!r}: choose a comma-separated list of {list(POLICY_NAMES)}"
        )
    return names


def enable_compilation_cache() -> str | None:
    """Use JAX's persistent compilation cache (``JAXMTT_CACHE_DIR``, default ``~/.cache/jaxmtt``).

    Set ``JAXMTT_CACHE_DIR=off`` to disable it. Returns the directory used, or None.
    """
    import os

    import jax

    where = os.environ.get("JAXMTT_CACHE_DIR", os.path.join("~", ".cache", "jaxmtt", "xla"))
    if where.lower() in ("off", "none", "0", ""):
        return None
    where = os.path.expanduser(where)
    os.makedirs(where, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return where


def run_command(args) -> int:
    """Handler of ``jaxmtt run``."""
    import dataclasses

    from jaxmtt.world.scenario_io import load_scenario

    scenario = load_scenario(args.scenario)
    if args.epochs is not None:
        if args.epochs < 1:
            raise ValueError(f"--epochs must be >= 1, got {args.epochs}")
        scenario = dataclasses.replace(
            scenario, sim=dataclasses.replace(scenario.sim, epochs=args.epochs)
        )
    if args.trials < 1:
        raise ValueError(f"--trials must be >= 1, got {args.trials}")
    policies = _parse_policies(args.policy)
    out = Path(args.out) if args.out else None
    enable_compilation_cache()
    summary = run_experiment(
        scenario,
        policies,
        trials=args.trials,
        seed=args.seed,
        out=out,
        progress=not args.quiet,
        force=args.force,
    )
    for name, p in summary["policies"].items():
        print(
            f"{name:>14}: {p['trials']} trials, mean OSPA {p['ospa_overall_mean']:.2f} m, "
            f"compile {p['compile_s']:.1f} s, {p['trial_s_median']:.2f} s per trial"
        )
    if out is not None:
        print(f"wrote {out / 'summary.json'} and {out / 'trials'}/")
    return 0


def add_run_parser(subparsers) -> None:
    """Register ``jaxmtt run``."""
    p = subparsers.add_parser(
        "run",
        help="run closed-loop trials of one or more policies",
        description="Run closed-loop trials on a scenario: per policy, the trial function is "
        "compiled once and run for every trial; each trial is written to "
        "OUT/trials/<policy>/<trial>.npz and the per-epoch OSPA summary to OUT/summary.json. "
        "Rerunning into the same OUT resumes: finished trials are kept, not recomputed.",
    )
    p.add_argument(
        "--scenario",
        default="parking",
        help="built-in scenario name or scenario TOML file (default: parking)",
    )
    p.add_argument(
        "--policy",
        default="base",
        help="policy, or comma-separated policies, to run (default: base)",
    )
    p.add_argument("--trials", type=int, default=10, help="number of trials (default: 10)")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default: 0)")
    p.add_argument("--epochs", type=int, default=None, help="override the scenario's epochs")
    p.add_argument("--out", default=None, help="output directory (default: print only)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the results in --out if they belong to a different configuration or seed "
        "(without it such a run is refused; the same configuration resumes)",
    )
    p.set_defaults(handler=run_command)
