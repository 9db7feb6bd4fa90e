"""``jaxmtt run``: closed-loop trials of one or more policies (:mod:`jaxmtt.experiments.run`).

The handler turns the options into a scenario, a list of policies and the typed arguments of
:func:`jaxmtt.experiments.run.run_experiment` (a sweep runs it once per point), stops on SIGTERM
as on Ctrl-C, and turns a time limit or an interruption into the exit status.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from jaxmtt.cli.common import (
    EXIT_TIME_LIMIT,
    POLICY_NAMES_HELP,
    HelpFormatter,
    examples,
    out_path,
)
from jaxmtt.experiments.executor import (
    TimeLimitExceeded,
    default_workers,
    enable_compilation_cache,
)
from jaxmtt.experiments.run import (
    PLANNER_WEIGHT,
    SEED_MAX,
    SMALL_RUN,
    TRIALS_MAX,
    check_run_options,
    duplicate_policy,
    parse_shard,
    run_experiment,
    small_run,
)
from jaxmtt.experiments.storage import write_json
from jaxmtt.utils.stderr_filter import filtered


def _parse_policies(text: str) -> list[str]:
    from jaxmtt.planning.policies import POLICY_NAMES, resolve_policy

    names = [p.strip() for p in text.split(",") if p.strip()]
    if not names:
        raise ValueError(
            f"--policy {text!r}: choose a comma-separated list of {list(POLICY_NAMES)} or "
            "'package.module:function' paths"
        )
    twice = duplicate_policy(names)
    if twice is not None:
        raise ValueError(f"--policy {text!r}: {twice}")
    for name in names:  # a custom policy's import path is checked here, before any compile
        try:
            resolve_policy(name)
        except ValueError as exc:
            raise ValueError(f"--policy {text!r}: {exc}") from None
    return names


def run_command(args: argparse.Namespace) -> int:
    """Handler of ``jaxmtt run``."""
    import dataclasses

    from jaxmtt.config import ConfigError
    from jaxmtt.config.toml_io import load_scenario

    scenario = load_scenario(args.scenario)
    if args.epochs is not None:
        try:
            scenario = dataclasses.replace(
                scenario, sim=dataclasses.replace(scenario.sim, epochs=args.epochs)
            )
        except ConfigError as exc:
            raise ValueError(f"--epochs {args.epochs}: {exc}") from None
    check_run_options(
        trials=args.trials,
        seed=args.seed,
        workers=1 if args.workers is None else args.workers,
        batch=args.batch,
        max_hours=args.max_hours,
    )
    policies = _parse_policies(args.policy)
    shard = parse_shard(args.shard)
    workers = args.workers
    if workers is None:  # one per core on a CPU; one process per accelerator otherwise
        import jax

        workers = default_workers() if jax.default_backend() == "cpu" else 1
        if small_run(policies, args.trials, len(args.sweep)):
            workers = 1
    out = Path(args.out) if args.out else None
    if args.ray_address and args.backend != "ray":
        raise ValueError("--ray-address needs --backend ray")
    enable_compilation_cache()
    if args.sweep:
        if out is None:
            raise ValueError("--sweep needs --out (one results directory per point is written)")
        from jaxmtt.experiments.sweep import parse_sweep, shape_groups, sweep_points

        axes = parse_sweep(args.sweep)
        points = sweep_points(scenario, axes)  # every point validated before any compile
        shapes = shape_groups(points)
    import signal

    def _terminate(signum, frame):  # SIGTERM (kill, cluster time limits): stop like Ctrl-C
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _terminate)
    options = dict(
        trials=args.trials,
        seed=args.seed,
        progress=not args.quiet,
        force=args.force,
        batch=args.batch,
        workers=workers,
        backend=args.backend,
        ray_address=args.ray_address,
        shard=shard,
        max_hours=args.max_hours,
    )
    try:
        with filtered():  # XLA's "Very slow compile?" banner becomes one line of ours
            if args.sweep:
                return _run_sweep(axes, points, shapes, policies, out, options)
            summary = run_experiment(scenario, policies, out=out, **options)
    except TimeLimitExceeded as exc:
        print(f"\nstopped: {exc}", file=sys.stderr)
        return EXIT_TIME_LIMIT
    except KeyboardInterrupt:
        where = f"rerun the same command to resume from {out}" if out else "nothing was saved"
        print(f"\ninterrupted: finished trials are saved; {where}", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    _print_summary(summary)
    if out is not None:
        print(f"wrote {out / 'summary.json'} and {out / 'trials'}/")
    return 0


def _run_sweep(axes, points, shapes: int, policies, out: Path, options: dict) -> int:
    """Run every point of a sweep into ``out/<point>``; write ``out/sweep.json``."""
    from jaxmtt.experiments.sweep import SWEEP_FILE, sweep_document

    quiet = not options["progress"]
    keys = ", ".join(a.key for a in axes)
    if not quiet:
        same = (
            "numbers only: one compiled program per policy for every point"
            if shapes == 1
            else f"{shapes} program shapes (a swept key fixes shapes or structure): each compiles "
            "once"
        )
        print(f"sweep: {len(points)} points of {keys}; {same}", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / SWEEP_FILE, sweep_document(axes, points))
    for i, pt in enumerate(points, 1):
        if not quiet:
            print(f"sweep point {i}/{len(points)}: {pt.name}", file=sys.stderr)
        summary = run_experiment(pt.scenario, policies, out=out / pt.name, **options)
        print(f"{pt.name}:")
        _print_summary(summary)
    print(f"wrote {out / SWEEP_FILE} and {len(points)} results directories in {out}/")
    return 0


def _print_summary(summary: dict) -> None:
    for name, p in summary["policies"].items():
        med = p["trial_s_median"]
        per = "no trial timed" if med is None or math.isnan(med) else f"{med:.2f} s per trial"
        print(
            f"{name:>14}: {p['trials']} trials, mean OSPA {p['ospa_overall_mean']:.2f} m, "
            f"compile {p['compile_s']:.1f} s, {per}"
        )


def add_run_parser(subparsers) -> None:
    """Register ``jaxmtt run``."""
    p = subparsers.add_parser(
        "run",
        help="run closed-loop trials of one or more policies",
        description="Run closed-loop trials on a scenario: per policy, the trial function is "
        "compiled once and run for every trial; each trial is written to "
        "OUT/trials/<policy>/<trial>.npz and the per-epoch OSPA summary to OUT/summary.json. "
        "Rerunning into the same OUT resumes: finished trials are kept, not recomputed, even "
        "after a kill; a different configuration into the same OUT is refused (see --force). "
        "Trial k of seed s always gives the same file, whatever --workers, --batch, --shard or "
        "--backend. Every trial file's SHA-256 is recorded in OUT/manifest.jsonl; on a resume a "
        "file that does not match (or is not a regular file) is moved to OUT/damaged/ and "
        "recomputed. Before computing, one line gives the run's size; after the first trial of "
        "each policy, an estimate of the time left.",
        formatter_class=HelpFormatter,
        epilog=examples(
            "# the paper's experiment",
            "jaxmtt run --policy base,greedy,agent-by-agent,all-at-once --trials 50 --out paper",
            "# a quick look: 2 trials of 10 epochs, then the report and the figures",
            "jaxmtt run --policy base,greedy --trials 2 --epochs 10 --out runs/quick",
            "jaxmtt report runs/quick && jaxmtt plot runs/quick",
            "# a custom policy (a function in mypkg/policies.py on PYTHONPATH; docs/extending.md)",
            "jaxmtt run --policy base,mypkg.policies:fly_east --trials 5 --out runs/mine",
            "# a cluster job array: shard 3 of 8, then merge",
            "jaxmtt run --policy agent-by-agent --trials 200 --shard 3/8 --out runs/s3",
        ),
    )
    p.add_argument(
        "--scenario",
        default="parking",
        help="built-in scenario name or scenario TOML file (default: parking)",
    )
    p.add_argument(
        "--policy",
        default="base",
        help="policy, or comma-separated policies, to run (default: base): "
        f"{', '.join(POLICY_NAMES_HELP)}, or a custom policy as package.module:function "
        "(a decision function or a factory of one, importable here; docs/extending.md)",
    )
    p.add_argument(
        "--trials",
        type=int,
        default=10,
        help=f"number of trials, in [1, {TRIALS_MAX}] (default: 10)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help=f"experiment seed, in [0, {SEED_MAX}] (default: 0)",
    )
    p.add_argument(
        "--epochs", type=int, default=None, help="override the scenario's epochs (sim.epochs)"
    )
    p.add_argument(
        "--max-hours",
        type=float,
        default=None,
        metavar="H",
        help="stop, with exit status 3 and the finished trials saved, as soon as the run is "
        "estimated (from the first trial of each policy on) to take more than H hours in all, "
        "or has taken them; rerun the same command to go on",
    )
    p.add_argument(
        "--out",
        type=out_path(),
        default=None,
        help="output directory (default: print only)",
    )
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="run every value of a scenario number (a dotted key of the scenario file: "
        "sim.noise_scale, tracker.p_d, agents[0].alpha, agents[*].alpha for every agent); "
        "repeat for a grid of all combinations. Needs --out: each point writes OUT/KEY=VALUE/ "
        "(the files of a plain run of that point) and OUT/sweep.json. Points that differ only "
        "in numbers share one compiled program per policy; `jaxmtt report OUT` shows OSPA "
        "against the swept value (docs/experiments.md)",
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bar, size line or time estimates (warnings and errors still print)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the results in --out if they belong to a different configuration or seed "
        "(without it such a run is refused; the same configuration resumes)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="W",
        help="worker processes that run trials in parallel (default: one per core, but 1 for a "
        f"small run: at most {SMALL_RUN} base-policy trials, a planning policy's trial counting "
        f"{PLANNER_WEIGHT}, no sweep); 1 runs "
        "everything in this process. Workers share JAX's persistent compilation cache "
        "(JAXMTT_CACHE_DIR, default ~/.cache/jaxmtt/xla; 'off' disables it), so each policy is "
        "compiled once. With --backend ray: the CPUs of the local Ray instance",
    )
    p.add_argument(
        "--batch",
        type=int,
        default=1,
        metavar="B",
        help="trials per compiled call, vmapped (default: 1); with several local JAX devices the "
        "batch is sharded over them and B must be a multiple of their number. Pays on "
        "accelerators, not on CPU (measured in docs/design.md)",
    )
    p.add_argument(
        "--shard",
        default=None,
        metavar="K/N",
        help="run only the K-th of N disjoint slices of the trials (1 <= K <= N; trials K-1, "
        "K-1+N, ...), e.g. for a cluster job array; combine the outputs with `jaxmtt merge`",
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where trials run: local processes (default) or Ray tasks (needs the `ray` extra: "
        'pip install "jaxmtt[ray]"); results are identical',
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="with --backend ray: address of a running Ray cluster (e.g. ray://head:10001 or "
        "auto); default: start a local Ray instance with --workers CPUs",
    )
    p.set_defaults(handler=run_command)
