"""Compile time: the default job from process start, per-policy trial compiles, edited reruns.

Four measurements, each in fresh processes (no in-process caches; the numbers are wall seconds
as a user waits for them):

(a) **default job**: ``jaxmtt run --scenario parking --policy base --trials 10`` in a subprocess
    with an EMPTY persistent compilation cache directory (``JAXMTT_CACHE_DIR``), wall time
    from before the interpreter starts to its exit (imports, compile, trials, files);
(b) **per-policy whole-trial program** (what ``jaxmtt run`` compiles: truth, sensing,
    tracking, consensus, OSPA and the decision of every epoch, ``experiments.executor.
    trial_program`` with its compiler options): in a subprocess per policy with the
    persistent cache disabled, ``jit(...).lower(...)`` (tracing and lowering) and
    ``.compile()`` timed apart (wall and this process's CPU seconds), and the StableHLO size
    (characters, and ops counted as lines with ``=``);
(c) **edited rerun**: the same job on a scenario file that differs from ``parking`` in one
    number (agent 0's sensor ``alpha``), reusing the cache directory that (a) filled: wall
    time from process start. Numbers are data (``jaxmtt.numbers``), so this reuses (a)'s
    compiled program: its wait is start-up, tracing and loading the program from the cache;
(d) **renamed edited rerun**: (c) on a copy that is also renamed (``name = "parking-renamed"``,
    and agent 0's ``alpha`` 0.1 -> 0.12), after (c) on the same cache. A name is a label, not a
    shape (``jaxmtt.numbers.LABEL_FIELDS``): it loads the same stored program, so (d) waits as
    long as (c); (d) - (c) is in the output (``renamed_minus_edited_s``).

The machine's load is recorded with every run (``load_average``, 1/5/15 min); on a shared
machine compare numbers only within one run. ``--quick`` (smoke test): 2 trials, one repeat,
only ``base`` in (b).

    python benchmarks/bench_compile.py [--quick] [--repeats N] [--trials N] [--policies P,...]
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import metadata, parser, print_table, write_json

ROOT = Path(__file__).resolve().parents[1]
POLICIES = ("base", "greedy", "agent-by-agent", "all-at-once")


def _env(cache_dir: str) -> dict[str, str]:
    env = dict(os.environ)
    env["JAXMTT_CACHE_DIR"] = cache_dir
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.pop("XLA_FLAGS", None)
    return env


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def run_job(scenario: str, trials: int, cache_dir: str, out: str) -> dict:
    """One ``jaxmtt run`` in a subprocess; wall seconds from before the interpreter starts."""
    cmd = [sys.executable, "-m", "jaxmtt", "run", "--scenario", scenario, "--policy", "base"]
    cmd += ["--trials", str(trials), "--out", out]
    load = _load()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=_env(cache_dir), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"jaxmtt run failed:\n{proc.stderr[-3000:]}")
    text = proc.stdout + proc.stderr
    m = re.search(r"(compiled|loaded from the compilation cache) in ([0-9.]+) s", text)
    return {
        "wall_s": wall,
        "compile_line_s": float(m.group(2)) if m else None,  # jaxmtt run's own compile line
        "loaded_from_cache": "loaded from the compilation cache" in text,
        "load_before": load,
    }


def child_trial(policy: str) -> None:
    """(b) in this process: trace/lower and compile the trial program of ``policy``, cold."""
    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    from jaxmtt.config.builtin_scenarios import builtin
    from jaxmtt.experiments.executor import scenario_numbers, trial_program, trial_truth
    from jaxmtt.sim.closed_loop import trial_key

    try:
        from jaxmtt.sim.closed_loop import trial_compiler_options
    except ImportError:  # a checkout from before compiler options (to measure "before")

        def trial_compiler_options(policy):
            return None

    sc = builtin("parking")
    shape, numbers = scenario_numbers(sc)
    truth = jax.block_until_ready(trial_truth(sc, 0, 0))
    fn = trial_program(shape, policy)
    options = trial_compiler_options(policy)
    load = _load()
    c0, t0 = time.process_time(), time.perf_counter()
    lowered = fn.lower(trial_key(0, 0), truth, numbers)
    c1, t1 = time.process_time(), time.perf_counter()
    lowered.compile(options)
    c2, t2 = time.process_time(), time.perf_counter()
    text = lowered.as_text()
    row = {
        "trace_s": t1 - t0,
        "compile_s": t2 - t1,
        "trace_cpu_s": c1 - c0,
        "compile_cpu_s": c2 - c1,
        "hlo_chars": len(text),
        "hlo_ops": sum(1 for line in text.splitlines() if " = " in line),
        "compiler_options": options,
        "load_before": load,
    }
    print("RESULT " + json.dumps(row))


def run_trial_compile(policy: str) -> dict:
    """(b) for one policy, in a fresh subprocess."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child-trial", policy]
    proc = subprocess.run(cmd, env=_env("off"), capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"trial compile of {policy} failed:\n{proc.stderr[-3000:]}")
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


def edited_scenario(path: Path, alpha: str = "0.11", name: str | None = None) -> str:
    """Write ``parking`` with agent 0's sensor alpha changed (0.1 -> ``alpha``) to ``path``.

    ``name``: the copy's name (default: ``parking``'s own).
    """
    import dataclasses

    from jaxmtt.config.builtin_scenarios import builtin
    from jaxmtt.config.toml_io import scenario_to_toml

    sc = builtin("parking")
    text = scenario_to_toml(sc if name is None else dataclasses.replace(sc, name=name))
    edited, n = re.subn(r"(?m)^alpha = 0\.1$", f"alpha = {alpha}", text, count=1)
    if n != 1:
        raise RuntimeError("could not find agent 0's 'alpha = 0.1' in the parking scenario file")
    path.write_text(edited)
    return str(path)


def _summary(values: list[float]) -> dict:
    v = np.asarray(values, float)
    return {"median_s": float(np.median(v)), "min_s": float(v.min()), "max_s": float(v.max())}


def main(argv=None) -> int:
    ap = parser("compile", __doc__, repeats=3)
    ap.add_argument("--trials", type=int, default=10, help="trials of the default job")
    ap.add_argument("--policies", default=",".join(POLICIES), help="policies of (b)")
    ap.add_argument("--child-trial", default=None, help=__import__("argparse").SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_trial:
        child_trial(args.child_trial)
        return 0
    reps = 1 if args.quick else args.repeats
    trials = 2 if args.quick else args.trials
    policies = ["base"] if args.quick else [p for p in args.policies.split(",") if p]

    jobs, edits, renames, per_policy = [], [], [], {p: [] for p in policies}
    with tempfile.TemporaryDirectory(prefix="bench_compile_") as tmp:
        for r in range(reps):
            cache = os.path.join(tmp, f"cache{r}")
            os.makedirs(cache)
            jobs.append(run_job("parking", trials, cache, os.path.join(tmp, f"a{r}")))
            toml = edited_scenario(Path(tmp) / "parking_alpha.toml")
            edits.append(run_job(toml, trials, cache, os.path.join(tmp, f"c{r}")))
            toml = edited_scenario(Path(tmp) / "renamed.toml", "0.12", "parking-renamed")
            renames.append(run_job(toml, trials, cache, os.path.join(tmp, f"d{r}")))
            for p in policies:  # round-robin with the jobs: load drift hits all alike
                per_policy[p].append(run_trial_compile(p))
            print(
                f"repeat {r + 1}/{reps}: default job {jobs[-1]['wall_s']:.1f} s, "
                f"edited rerun {edits[-1]['wall_s']:.1f} s, renamed edited rerun "
                f"{renames[-1]['wall_s']:.1f} s, load {_load():.1f}",
                flush=True,
            )

    rows = []
    trial_results = {}
    for p, runs in per_policy.items():
        med = {k: float(np.median([x[k] for x in runs])) for k in runs[0] if k.endswith("_s")}
        trial_results[p] = {
            **med,
            "hlo_chars": runs[0]["hlo_chars"],
            "hlo_ops": runs[0]["hlo_ops"],
            "compiler_options": runs[0]["compiler_options"],
            "runs": runs,
        }
        rows.append([p, med["trace_s"], med["compile_s"], med["compile_cpu_s"], runs[0]["hlo_ops"]])
    print(f"(a) default job, {trials} trials, cold cache: {_summary([j['wall_s'] for j in jobs])}")
    print(f"(c) edited rerun, warm cache: {_summary([j['wall_s'] for j in edits])}")
    print(f"(d) renamed edited rerun, warm cache: {_summary([j['wall_s'] for j in renames])}")
    gaps = [d["wall_s"] - c["wall_s"] for c, d in zip(edits, renames, strict=True)]
    print(
        f"(d) - (c), per repeat: {', '.join(f'{g:+.2f}' for g in gaps)} s; (d) loaded the "
        f"stored program in {sum(j['loaded_from_cache'] for j in renames)}/{len(renames)} runs"
    )
    for tag, runs in (("c", edits), ("d", renames)):  # jaxmtt run's own compile/loaded line
        lines = ", ".join(f"{j['compile_line_s']}" for j in runs)
        print(f"({tag}) compile line of jaxmtt run, per repeat: {lines} s")
    print("(b) whole-trial programs, cold (medians):")
    print_table(["policy", "trace s", "compile s", "compile CPU s", "HLO ops"], rows)

    config = {
        "scenario": "parking",
        "trials": trials,
        "policies": policies,
        "edit": "agents[0].alpha 0.1 -> 0.11",
        "renamed_edit": "name parking -> parking-renamed, agents[0].alpha 0.1 -> 0.12",
        "cpu_affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    }
    doc = {
        **metadata("bench_compile", args.quick, config),
        "default_job": {**_summary([j["wall_s"] for j in jobs]), "runs": jobs},
        "edited_rerun": {**_summary([j["wall_s"] for j in edits]), "runs": edits},
        "renamed_edited_rerun": {**_summary([j["wall_s"] for j in renames]), "runs": renames},
        "renamed_minus_edited_s": gaps,
        "trial_programs": trial_results,
        "load_average_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    write_json(doc, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
