"""Decision latency of each policy at the default settings (parking scenario).

The decision state is the fleet after a few base-policy epochs of a parking trial (all targets
in the initial views confirmed). For each policy the jitted decision function is compiled once
(compile seconds reported separately), then called ``--repeats`` times with fresh keys; each
call is timed with ``block_until_ready``; the median and the spread are reported and written to
``benchmarks/results/bench_decision.json``.

    python benchmarks/bench_decision.py [--quick] [--repeats N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxmtt.fleet import FleetState, fleet_params
from jaxmtt.planning.policies import POLICY_NAMES, make_policy
from jaxmtt.sim.closed_loop import simulate, trial_key
from jaxmtt.types import AgentState
from jaxmtt.world.scenario_io import load_scenario


def decision_state(scenario, warm_epochs: int = 5):
    """Fleet state after ``warm_epochs`` base-policy epochs of trial 0."""
    sc = dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim, epochs=warm_epochs))
    res = jax.jit(lambda k: simulate(k, sc, make_policy("base", sc)))(trial_key(0, 0))
    tables = jax.tree.map(lambda a: a[-1], res.tables)
    agents = AgentState(res.agent_pos[-1], res.agent_theta[-1], res.control[-1])
    n = len(scenario.agents)
    return FleetState(agents, tables, jnp.zeros(n, jnp.int32), res.control[-1])


def time_policy(name, scenario, state, params, repeats):
    decide = jax.jit(make_policy(name, scenario))
    t0 = time.perf_counter()
    compiled = decide.lower(jax.random.PRNGKey(0), state, params).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(jax.random.PRNGKey(0), state, params))  # warm-up
    times = []
    for k in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(jax.random.PRNGKey(k + 1), state, params))
        times.append(time.perf_counter() - t0)
    t = np.asarray(times) * 1e3
    return {
        "policy": name,
        "compile_s": compile_s,
        "median_ms": float(np.median(t)),
        "p10_ms": float(np.percentile(t, 10)),
        "p90_ms": float(np.percentile(t, 90)),
        "repeats": repeats,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small settings, a few repeats (CI)")
    ap.add_argument("--repeats", type=int, default=20, help="timed calls per policy")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_decision.json"))
    args = ap.parse_args(argv)
    sc = load_scenario("parking")
    repeats = args.repeats
    if args.quick:
        sc = dataclasses.replace(
            sc, planner=dataclasses.replace(sc.planner, samples=8, population=8, generations=2)
        )
        repeats = min(repeats, 3)
    state = decision_state(sc)
    params = fleet_params(sc)
    rows = [time_policy(p, sc, state, params, repeats) for p in POLICY_NAMES]
    print(f"{'policy':>15} {'compile s':>10} {'median ms':>10} {'p10':>8} {'p90':>8}")
    for r in rows:
        print(
            f"{r['policy']:>15} {r['compile_s']:10.1f} {r['median_ms']:10.1f} "
            f"{r['p10_ms']:8.1f} {r['p90_ms']:8.1f}"
        )
    doc = {
        "benchmark": "bench_decision",
        "device": str(jax.devices()[0]),
        "device_kind": jax.devices()[0].device_kind,
        "jax_version": jax.__version__,
        "machine": platform.platform(),
        "cpu_count": __import__("os").cpu_count(),
        "quick": args.quick,
        "config": {"scenario": sc.name, "planner": dataclasses.asdict(sc.planner)},
        "results": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
