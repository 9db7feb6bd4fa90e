"""The ``tracker``-fidelity Q-value called 1,000 times in a child process with a timeout.

The parent starts a child process that jits ``q_values_from_samples`` with
``planner.fidelity = "tracker"`` on the parking lot (belief of ``bench_q.py``), compiles it and
calls it ``--calls`` times, printing one line per call; the parent kills the child after
``--timeout`` seconds without a new line and reports whether every call returned (a hang never
blocks this script). Optional ``--xla-flags`` go to the child's ``XLA_FLAGS``. With
``--out FILE`` the summary (calls returned, compile time, median and maximum call time) is
written as JSON.

Why it exists (jaxmtt issue 15): the tracker fidelity's first kernel ran the closed loop's
tracker and consensus inside the rollout (an auction ``while_loop``, exact JPDA, births and
deletions, vmapped over candidates and samples). On the 2-core CPU (jax 0.10.2) at population
32, 50 samples, horizon 5 its first call never returned (2 of 2 runs; every thread in a futex
wait, no CPU used) unless XLA's concurrency-optimised scheduler was switched off, and then took
13 s per call. The imagined tracker that replaced it (``jaxmtt.planning.imagined``: fixed
shapes, no ``while_loop``, no auction, no sort) is checked here the way the issue asked: 1,000
consecutive calls in a subprocess under a timeout (``docs/planning.md``, "The tracker fidelity").

    python benchmarks/repro_tracker_fidelity.py --calls 1000 --timeout 120
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path


def child(population: int, samples: int, horizon: int, calls: int) -> None:
    import dataclasses

    import jax
    import jax.numpy as jnp

    from jaxmtt.config.builtin_scenarios import builtin
    from jaxmtt.fleet import fleet_params
    from jaxmtt.planning.belief import Belief
    from jaxmtt.planning.qvalue import PlanInputs, draw_samples, q_values_from_samples

    sc = builtin("parking")
    pl = dataclasses.replace(sc.planner, fidelity="tracker", samples=samples, horizon=horizon)
    sc = dataclasses.replace(sc, planner=pl)
    mean = jnp.array(
        [[27, 1, 1, 1], [42, 7, -1, 0], [23, 32, 1.5, 0.5], [10, 56, 1, -0.5], [0] * 4, [0] * 4],
        jnp.float32,
    )
    cov = jnp.broadcast_to(jnp.diag(jnp.array([2.0, 2.0, 1.0, 1.0], jnp.float32)), (6, 4, 4))
    belief = Belief(mean, cov, jnp.array([1, 1, 1, 1, 0, 0], bool))
    pos = jnp.array([a.start for a in sc.agents], jnp.float32)
    inputs = PlanInputs(belief, pos, fleet_params(sc))
    u = jax.random.uniform(jax.random.PRNGKey(1), (population, 3, 2), minval=-5.0, maxval=5.0)
    trajs, keys = draw_samples(jax.random.PRNGKey(0), belief, sc)
    fn = jax.jit(lambda tr, kk, inp, uu: q_values_from_samples(tr, kk, inp, uu, sc))
    t0 = time.perf_counter()
    compiled = fn.lower(trajs, keys, inputs, u).compile()
    print(json.dumps({"compile_s": time.perf_counter() - t0}), flush=True)
    for i in range(calls):
        t0 = time.perf_counter()
        q = jax.block_until_ready(compiled(trajs, keys, inputs, u))
        print(
            json.dumps({"call": i, "s": time.perf_counter() - t0, "q": float(q.mean())}), flush=True
        )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--population", type=int, default=32)
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--horizon", type=int, default=5)
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds without a new line")
    ap.add_argument("--xla-flags", default="", help="XLA_FLAGS of the child")
    ap.add_argument("--out", default="", help="write the summary here (JSON)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.population, args.samples, args.horizon, args.calls)
        return 0
    env = dict(os.environ, XLA_FLAGS=args.xla_flags)
    cmd = [sys.executable, __file__, "--child", *(argv if argv is not None else sys.argv[1:])]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True)
    lines: list[dict] = []
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    while True:
        if not sel.select(timeout=args.timeout):
            proc.kill()
            break
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(json.loads(line))
        if lines[-1].get("call", 0) % 100 == 0:  # compile line, then every 100th call
            print(line, end="", flush=True)
    proc.wait()
    returned = sum("call" in x for x in lines)
    times = [x["s"] for x in lines if "call" in x]
    summary = {
        "calls_returned": returned,
        "calls": args.calls,
        "hung": returned < args.calls,
        "timeout_s": args.timeout,
        "compile_s": next((x["compile_s"] for x in lines if "compile_s" in x), None),
        "median_call_s": statistics.median(times) if times else None,
        "max_call_s": max(times) if times else None,
        "population": args.population,
        "samples": args.samples,
        "horizon": args.horizon,
        "xla_flags": args.xla_flags,
    }
    print(json.dumps(summary))
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    return 0 if returned == args.calls else 1


if __name__ == "__main__":
    raise SystemExit(main())
