"""Q-value throughput at the paper's settings: vmapped JAX vs per-candidate calls vs numpy.

Settings: parking scenario, 3 agents, 4 targets (belief of 6 slots, 4 valid), 50 samples,
horizon 5, population 32, float32. Three implementations of the same ``information``-fidelity
Q-value (``docs/planning.md``), on the same samples:

(a) ``q_values_from_samples`` (fused kernel) for the whole population in one jitted call;
(b) the same jitted kernel called once per candidate from Python (population 1, not vmapped);
(c) numpy: the reference the tests check the kernels against (``tests/references/numpy_qvalue.py``,
    imported as ``references.numpy_qvalue``), vectorised over candidates, samples, agents and
    tracks the way a careful numpy user would write it (batched ``np.linalg.inv``, ``einsum``),
    checked equal to (a);
(d) the ``tracker`` fidelity (``planner.fidelity = "tracker"``: imagined scans with misses, noise
    and false alarms, JPDA by 5 LBP sweeps; ``jaxmtt.planning.imagined``) for the same population
    and samples in one jitted call, with one scan key per sample; its ratio to (a) is
    ``tracker_over_information`` (the median ratio of calls timed round-robin);
(e) the same with exact JPDA (``planner.rollout_association = "exact"``; not with ``--quick``).

Every JAX call is timed with ``block_until_ready``; compile time is reported separately; the median
over repeats is written to ``benchmarks/results/bench_q.json``.

    python benchmarks/bench_q.py [--quick] [--repeats N]
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import metadata, parser, stats, time_calls, time_interleaved, write_json
from references import numpy_qvalue

from jaxmtt.config.toml_io import load_scenario
from jaxmtt.fleet import fleet_params
from jaxmtt.planning.belief import Belief
from jaxmtt.planning.qvalue import PlanInputs, draw_samples, q_values_from_samples


def _median_time(fn, repeats):
    """(median, p10, p90) seconds of ``repeats`` calls (results blocked on), no warm-up."""
    s = stats(time_calls(fn, repeats, warmup=0), "s")
    return s["median_s"], s["p10_s"], s["p90_s"]


def main(argv=None) -> int:
    ap = parser("bench_q", __doc__, repeats=30)
    ap.add_argument("--population", type=int, default=32)
    args = ap.parse_args(argv)
    reps = 3 if args.quick else args.repeats
    sc = load_scenario("parking")
    params = fleet_params(sc)
    mean = jnp.array(
        [
            [27, 1, 1, 1],
            [42, 7, -1, 0],
            [23, 32, 1.5, 0.5],
            [10, 56, 1, -0.5],
            [0, 0, 0, 0],
            [0, 0, 0, 0],
        ],
        jnp.float32,
    )
    cov = jnp.broadcast_to(jnp.diag(jnp.array([2.0, 2.0, 1.0, 1.0], jnp.float32)), (6, 4, 4))
    belief = Belief(mean, cov, jnp.array([1, 1, 1, 1, 0, 0], bool))
    pos = jnp.array([a.start for a in sc.agents], jnp.float32)
    inputs = PlanInputs(belief, pos, params)
    P = args.population
    U = jax.random.uniform(jax.random.PRNGKey(1), (P, 3, 2), minval=-5.0, maxval=5.0)
    trajs, _ = draw_samples(jax.random.PRNGKey(0), belief, sc)

    pop_fn = jax.jit(lambda tr, inp, u: q_values_from_samples(tr, None, inp, u, sc))
    t0 = time.perf_counter()
    q_jax = jax.block_until_ready(pop_fn(trajs, inputs, U))
    compile_a = time.perf_counter() - t0
    a = _median_time(lambda: pop_fn(trajs, inputs, U), reps)

    one = U[:1]
    t0 = time.perf_counter()
    jax.block_until_ready(pop_fn(trajs, inputs, one))
    compile_b = time.perf_counter() - t0
    b = _median_time(
        lambda: [jax.block_until_ready(pop_fn(trajs, inputs, U[i : i + 1])) for i in range(P)], reps
    )

    tracker = {}
    variants = [("d_tracker_fidelity_lbp", "lbp"), ("e_tracker_fidelity_exact", "exact")]
    for name, assoc in variants[:1] if args.quick else variants:  # --quick: LBP only
        pl = dataclasses.replace(sc.planner, fidelity="tracker", rollout_association=assoc)
        sc_t = dataclasses.replace(sc, planner=pl)
        _, scan_keys = draw_samples(jax.random.PRNGKey(0), belief, sc_t)
        fn = jax.jit(lambda tr, kk, inp, u, sc_t=sc_t: q_values_from_samples(tr, kk, inp, u, sc_t))
        t0 = time.perf_counter()
        compiled = fn.lower(trajs, scan_keys, inputs, U).compile()
        compile_t = time.perf_counter() - t0
        q_t = np.asarray(jax.block_until_ready(compiled(trajs, scan_keys, inputs, U)))
        if not np.all(np.isfinite(q_t)):
            raise SystemExit(f"{name}: non-finite Q-values")
        t = _median_time(lambda c=compiled, k=scan_keys: c(trajs, k, inputs, U), reps)
        tracker[name] = {"median_s": t[0], "p10_s": t[1], "p90_s": t[2], "compile_s": compile_t}
        if assoc == "lbp":
            # the ratio to (a) from calls timed round-robin (one of each per round), so that a
            # busy spell of the machine slows both alike
            pair = time_interleaved(
                {
                    "information": lambda: pop_fn(trajs, inputs, U),
                    "tracker": lambda c=compiled, k=scan_keys: c(trajs, k, inputs, U),
                },
                reps,
            )
            ratios = pair["tracker"] / pair["information"]

    args_np = (np.asarray(trajs), *(np.asarray(a) for a in belief), np.asarray(pos), np.asarray(U))
    q_np = numpy_qvalue.q_values(*args_np, sc)
    max_rel = float(np.max(np.abs(q_np - np.asarray(q_jax)) / np.abs(q_np)))
    c = _median_time(lambda: numpy_qvalue.q_values(*args_np, sc), max(1, reps // 3))
    rows = {
        "a_vmapped_jit_population": {
            "median_s": a[0],
            "p10_s": a[1],
            "p90_s": a[2],
            "compile_s": compile_a,
        },
        "b_per_candidate_jit_calls": {
            "median_s": b[0],
            "p10_s": b[1],
            "p90_s": b[2],
            "compile_s": compile_b,
        },
        "c_numpy_vectorised": {"median_s": c[0], "p10_s": c[1], "p90_s": c[2]},
        **tracker,
    }
    qps = {k: P / v["median_s"] for k, v in rows.items()}
    print(f"population {P}, 50 samples, horizon 5, 3 agents, 4 targets")
    print(f"max relative difference numpy vs JAX: {max_rel:.1e}")
    for k, v in rows.items():
        print(f"{k:>28}: {1e3 * v['median_s']:8.2f} ms per population  ({qps[k]:9.0f} Q-evals/s)")
    print(
        f"ratio numpy / vmapped JAX: {rows['c_numpy_vectorised']['median_s'] / a[0]:.1f}x; "
        f"per-candidate / vmapped: {b[0] / a[0]:.1f}x"
    )
    ratio = float(np.median(ratios))
    print(
        f"tracker fidelity (LBP) / information fidelity: {ratio:.1f}x (median of {len(ratios)} "
        f"interleaved rounds; p10 {np.percentile(ratios, 10):.1f}x, p90 "
        f"{np.percentile(ratios, 90):.1f}x)"
    )
    config = {
        "population": P,
        "samples": sc.planner.samples,
        "horizon": sc.planner.horizon,
        "agents": 3,
        "targets": 4,
    }
    doc = {
        **metadata("bench_q", args.quick, config),
        "max_rel_diff_numpy_vs_jax": max_rel,
        "tracker_over_information": ratio,
        "tracker_over_information_p10_p90": [
            float(np.percentile(ratios, 10)),
            float(np.percentile(ratios, 90)),
        ],
        "results": rows,
        "q_evals_per_s": qps,
    }
    write_json(doc, args.out)
    return 0 if max_rel < 1e-3 else 1


if __name__ == "__main__":
    raise SystemExit(main())
