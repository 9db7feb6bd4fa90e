"""Reproduce the ``tracker``-fidelity hang (jaxmtt issue 15); never blocks: a child has a timeout.

The parent starts a child process that jits ``q_values_from_samples`` with
``planner.fidelity = "tracker"`` on the parking lot (belief of ``bench_q.py``), compiles it and
calls it ``--calls`` times, printing one line per call; the parent kills the child after
``--timeout`` seconds without a new line and reports whether every call returned. Optional
``--xla-flags`` go to the child's ``XLA_FLAGS`` (e.g.
``--xla_cpu_enable_concurrency_optimized_scheduler=false``).

What it showed on the 2-core CPU (jax 0.10.2), population 32, 50 samples, horizon 5: with no
flags the first call never returned (2 of 2 runs; every thread in a futex wait, no CPU used),
and neither with ``--xla_cpu_use_xnnpack=false`` or an empty ``ynn`` fusion type; with
``--xla_cpu_multi_thread_eigen=false`` one call returned (12.5 s), the next hung; with
``--xla_cpu_enable_concurrency_optimized_scheduler=false`` 3 of 3 calls returned, 13 s each.
Population 8, 10 samples, horizon 3: 6 of 6 calls in 0.3 s. ``planner.fidelity = "tracker"`` is
refused for planning until this is understood (``jaxmtt.config.check_fidelity_usable``).

    python benchmarks/repro_tracker_fidelity.py --calls 3 --timeout 120
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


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
    ap.add_argument("--calls", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds without a new line")
    ap.add_argument("--xla-flags", default="", help="XLA_FLAGS of the child")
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
        print(line, end="", flush=True)
    proc.wait()
    returned = sum("call" in x for x in lines)
    print(
        json.dumps({"calls_returned": returned, "calls": args.calls, "hung": returned < args.calls})
    )
    return 0 if returned == args.calls else 1


if __name__ == "__main__":
    raise SystemExit(main())
