"""Shared parts of the benchmark scripts: arguments, timing, JSON metadata, tables.

Every script in ``benchmarks/`` imports this module (it sits next to them, so ``python
benchmarks/bench_x.py`` finds it); importing it puts ``tests/`` on ``sys.path``, so that the
scripts import the references they share with the tests (``tests/references/``: the numpy
Q-value, Stone Soup's JPDA scan) as ``references``. Conventions:

* ``--quick`` (small settings, CI smoke test), ``--repeats N``, ``--out PATH`` (default
  ``benchmarks/results/NAME.json``);
* compile seconds are measured separately (``jit(...).lower(...).compile()``), then every timed
  call is wrapped in ``jax.block_until_ready``;
* compared variants are timed interleaved (round-robin over the variants in each repeat), so
  that load drift on a shared machine hits them alike; medians and p10/p90 are reported;
* the JSON starts with the same metadata in every script (:func:`metadata`).

Nothing here assumes a CPU: the device name, kind and platform are recorded from
``jax.devices()[0]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
#: ``tests/``, whose ``references`` package (shared with the tests) the scripts import.
TESTS = Path(__file__).resolve().parents[1] / "tests"
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))


def parser(name: str, doc: str | None, *, repeats: int) -> argparse.ArgumentParser:
    """The common command line: ``--quick``, ``--repeats`` and ``--out``."""
    first = (doc or name).strip().splitlines()[0]
    ap = argparse.ArgumentParser(description=first)
    ap.add_argument("--quick", action="store_true", help="small settings, a few repeats (CI)")
    ap.add_argument("--repeats", type=int, default=repeats, help="timed calls per variant")
    ap.add_argument("--out", default=str(RESULTS / f"{name}.json"), help="JSON output path")
    return ap


def device_info() -> dict[str, Any]:
    """Device, JAX and host of this run."""
    dev = jax.devices()[0]
    return {
        "device": str(dev),
        "device_kind": dev.device_kind,
        "platform": dev.platform,
        "device_count": jax.device_count(),
        "jax_version": jax.__version__,
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "compilation_cache_dir": jax.config.jax_compilation_cache_dir,  # None: compiles are real
    }


def metadata(benchmark: str, quick: bool, config: Mapping[str, Any]) -> dict[str, Any]:
    """The head of every result file: name, device, versions, date, quick flag, configuration."""
    return {
        "benchmark": benchmark,
        **device_info(),
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "quick": bool(quick),
        "config": dict(config),
    }


def write_json(doc: Mapping[str, Any], out: str | os.PathLike) -> Path:
    """Write ``doc`` as indented standard JSON (parents created); print and return the path.

    An undefined value (NaN, infinity) is written as ``null``, as every JSON jaxmtt writes.
    """
    from jaxmtt.experiments.storage import dumps_json

    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps_json(doc, indent=2) + "\n")
    print(f"wrote {path}")
    return path


#: XLA options of ``--quick`` runs (smoke tests): skip the backend's optimisation passes, which
#: take most of the compile time. Quick timings are not benchmark numbers.
QUICK_COMPILER_OPTIONS = {"xla_backend_optimization_level": 0}


def compiler_options(quick: bool) -> dict[str, Any] | None:
    """The XLA compiler options of a run: :data:`QUICK_COMPILER_OPTIONS` when ``quick``."""
    return dict(QUICK_COMPILER_OPTIONS) if quick else None


def compile_jitted(
    fn: Callable, *args: Any, options: Mapping[str, Any] | None = None
) -> tuple[Callable, float]:
    """Compile ``jax.jit(fn)`` (or an already jitted function) for ``args``.

    Args:
        fn: The function (jitted here unless it already has ``lower``).
        *args: Example arguments (their shapes and dtypes are compiled for).
        options: XLA compiler options (``None``: the defaults).

    Returns:
        ``(compiled, seconds)``: the ahead-of-time compiled executable and the seconds that
        tracing, lowering and compiling took.
    """
    jitted = fn if hasattr(fn, "lower") else jax.jit(fn)
    t0 = time.perf_counter()
    compiled = jitted.lower(*args).compile(dict(options) if options else None)
    return compiled, time.perf_counter() - t0


def timed_call(fn: Callable[[], Any]) -> float:
    """Seconds of one call of ``fn``, its result blocked on with ``jax.block_until_ready``."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


def time_calls(fn: Callable[[], Any], repeats: int, *, warmup: int = 1) -> np.ndarray:
    """Seconds of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        jax.block_until_ready(fn())
    return np.array([timed_call(fn) for _ in range(repeats)])


def time_interleaved(
    fns: Mapping[str, Callable[[], Any]],
    repeats: int,
    *,
    warmup: int = 1,
    budget_s: float | None = None,
) -> dict[str, np.ndarray]:
    """Seconds per call of several variants, timed round-robin (one call of each per repeat).

    Args:
        fns: Variant name -> zero-argument call (its result is blocked on).
        repeats: Timed rounds.
        warmup: Untimed rounds first.
        budget_s: Optional wall-clock budget: stop after the round in which it is exceeded
            (at least one timed round is always made).

    Returns:
        Variant name -> array of seconds (same length for every variant).
    """
    for _ in range(warmup):
        for fn in fns.values():
            jax.block_until_ready(fn())
    out: dict[str, list[float]] = {k: [] for k in fns}
    t_start = time.perf_counter()
    for _ in range(repeats):
        for k, fn in fns.items():
            out[k].append(timed_call(fn))
        if budget_s is not None and time.perf_counter() - t_start > budget_s:
            break
    return {k: np.array(v) for k, v in out.items()}


def stats(seconds: Sequence[float] | np.ndarray, unit: str = "ms") -> dict[str, float | int]:
    """Median, p10 and p90 of timings in ``unit`` (``"s"``, ``"ms"`` or ``"us"``)."""
    scale = {"s": 1.0, "ms": 1e3, "us": 1e6}[unit]
    t = np.asarray(seconds, float) * scale
    return {
        f"median_{unit}": float(np.median(t)),
        f"p10_{unit}": float(np.percentile(t, 10)),
        f"p90_{unit}": float(np.percentile(t, 90)),
        "repeats": int(t.size),
    }


def print_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """Print rows as a Markdown table (floats with 3 significant digits)."""

    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3g}" if abs(v) < 1e4 else f"{v:,.0f}"
        return str(v)

    cells = [[fmt(v) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    print("| " + " | ".join(h.rjust(w) for h, w in zip(headers, widths, strict=True)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in cells:
        print("| " + " | ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) + " |")


def with_epochs(scenario, epochs: int):
    """The scenario with ``sim.epochs`` replaced."""
    return dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim, epochs=epochs))


def decision_state(scenario, warm_epochs: int = 5, options: Mapping[str, Any] | None = None):
    """Fleet state after ``warm_epochs`` base-policy epochs of trial 0 (a decision instant).

    ``options`` are XLA compiler options of the simulation (see :func:`compiler_options`).

    Returns:
        ``(state, truth_pos, truth_exists)``: the :class:`jaxmtt.fleet.FleetState` and the true
        target positions and existence at that instant.
    """
    from jaxmtt.planning.policies import make_policy
    from jaxmtt.sim.closed_loop import simulate, trial_key

    sc = with_epochs(scenario, warm_epochs)
    key = trial_key(0, 0)
    sim, _ = compile_jitted(
        lambda k: simulate(k, sc, make_policy("base", sc)), key, options=options
    )
    res = sim(key)
    return state_at(res, -1), res.truth.pos[-1], res.truth.exists[-1]


def state_at(res, epoch: int):
    """The :class:`jaxmtt.fleet.FleetState` at the end of ``epoch`` of a trial result."""
    from jaxmtt.fleet import FleetState
    from jaxmtt.types import AgentState

    tables = jax.tree.map(lambda a: a[epoch], res.tables)
    agents = AgentState(res.agent_pos[epoch], res.agent_theta[epoch], res.control[epoch])
    n = res.agent_pos.shape[1]
    return FleetState(agents, tables, jnp.zeros(n, jnp.int32), res.control[epoch])
