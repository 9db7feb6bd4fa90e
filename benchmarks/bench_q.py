"""Q-value throughput at the paper's settings: vmapped JAX vs per-candidate calls vs numpy.

Settings: parking scenario, 3 agents, 4 targets (belief of 6 slots, 4 valid), 50 samples,
horizon 5, population 32, float32. Three implementations of the same ``information``-fidelity
Q-value (``docs/planning.md``), on the same samples:

(a) ``q_values_from_samples`` (fused kernel) for the whole population in one jitted call;
(b) the same jitted kernel called once per candidate from Python (population 1, not vmapped);
(c) a numpy implementation vectorised over candidates, samples, agents and tracks the way a
    careful numpy user would write it (batched ``np.linalg.inv``, ``einsum``), checked equal to (a).

Every JAX call is timed with ``block_until_ready``; compile time is reported separately; the median
over repeats is written to ``benchmarks/results/bench_q.json``.

    python benchmarks/bench_q.py [--quick] [--repeats N]
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import metadata, parser, stats, time_calls, write_json

from jaxmtt.fleet import fleet_params
from jaxmtt.models.motion import ncv_matrices
from jaxmtt.planning.belief import Belief
from jaxmtt.planning.qvalue import PlanInputs, draw_samples, q_values_from_samples
from jaxmtt.world.scenario_io import load_scenario


def numpy_q(trajs, belief, agent_pos, U, scenario):
    """Vectorised numpy Q-value (information fidelity, same formula as the JAX kernels).

    Covers the settings of the benchmark's scenario: both rewards, ``planner.search``, no
    terminal cost, consensus rule ``"paper"``, rectangles only, one imagined step per epoch.
    """
    pl, cs, sim = scenario.planner, scenario.consensus, scenario.sim
    tau = sim.dt * sim.steps_per_epoch
    F, Q = ncv_matrices(tau, scenario.target_sigma_a)
    S, T = trajs.shape[0], trajs.shape[2]
    P, n = U.shape[0], U.shape[1]
    B = P * S
    ag = scenario.agents
    fov = np.array([a.sensor.fov for a in ag])
    alpha = np.array([a.sensor.alpha for a in ag])
    r0 = np.array([a.sensor.r0 for a in ag])
    v_max = np.array([a.v_max for a in ag])
    v0 = np.array([a.v0 for a in ag])
    d0 = np.array([a.base_radius for a in ag])
    rects = np.array(scenario.map.rects, dtype=float).reshape(-1, 4)
    valid = np.asarray(belief.valid)
    om0 = np.linalg.inv(np.asarray(belief.cov, float))
    q0 = np.einsum("tij,tj->ti", om0, np.asarray(belief.mean, float))
    omega = np.broadcast_to(om0, (B, n, T, 4, 4)).copy()
    q = np.broadcast_to(q0, (B, n, T, 4)).copy()
    pos = np.broadcast_to(np.asarray(agent_pos, float), (B, n, 2)).copy()
    first = np.repeat(np.asarray(U, float), S, axis=0)  # b = p * S + s
    ys = np.tile(np.asarray(trajs, float)[..., :2], (P, 1, 1, 1))  # [B, N1, T, 2]
    total = np.zeros(B)
    eye = np.eye(n, dtype=bool)
    for k in range(pl.horizon):
        cov = np.linalg.inv(omega)
        mean = np.einsum("bntij,bntj->bnti", cov, q)
        if k == 0:
            act = first
        else:
            d = mean[..., :2] - pos[:, :, None, :]
            dist = np.linalg.norm(d, axis=-1)
            ok = valid[None, None] & (dist <= d0[None, :, None])
            if pl.search == "uncertain":  # nothing within d0: the most uncertain track anywhere
                ok = np.where(ok.any(-1, keepdims=True), ok, valid[None, None])
            tr = np.where(ok, np.trace(omega, axis1=-2, axis2=-1), np.inf)
            pick = np.argmin(tr, axis=-1)
            has = ok.any(-1)
            dv = np.take_along_axis(d, pick[..., None, None], axis=2)[:, :, 0]
            dd = np.linalg.norm(dv, axis=-1)
            speed = np.minimum(v0[None], dd / tau)
            go = has & (dd > 0)
            act = np.where(
                go[..., None], dv / np.where(dd > 0, dd, 1)[..., None] * speed[..., None], 0
            )
        sp = np.linalg.norm(act, axis=-1)
        act = act * np.where(sp > v_max, v_max / np.where(sp > 0, sp, 1), 1)[..., None]
        pos = pos + tau * act
        mean = mean @ F.T
        cov = F @ cov @ F.T + Q
        omega = np.linalg.inv(cov)
        q = np.einsum("bntij,bntj->bnti", omega, mean)
        y = ys[:, k + 1]  # [B, T, 2]
        occl = np.zeros(y.shape[:2], bool)
        for x0, x1, y0, y1 in rects:
            occl |= (y[..., 0] >= x0) & (y[..., 0] <= x1) & (y[..., 1] >= y0) & (y[..., 1] <= y1)
        dxy = y[:, None] - pos[:, :, None]  # [B, n, T, 2]
        seen = (valid & ~occl)[:, None] & np.all(np.abs(dxy) <= fov[None, :, None, None] / 2, -1)
        dist = np.linalg.norm(dxy, axis=-1)
        r = np.maximum(dist, r0[None, :, None])
        c = np.where(dist > 0, dxy[..., 0] / np.where(dist > 0, dist, 1), 1.0)
        s = np.where(dist > 0, dxy[..., 1] / np.where(dist > 0, dist, 1), 0.0)
        G = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        Dinv = np.zeros(G.shape)
        Dinv[..., 0, 0] = 1 / (0.1 * r)
        Dinv[..., 1, 1] = 1 / (0.1 * np.pi * r)
        Rinv = G @ Dinv @ np.swapaxes(G, -1, -2) / alpha[None, :, None, None, None]
        Rinv = np.where(seen[..., None, None], Rinv, 0.0)
        omega[..., :2, :2] += Rinv
        q[..., :2] += np.einsum("bntij,btj->bnti", Rinv, y)
        diff = pos[:, :, None] - pos[:, None]
        adj = (np.sum(diff**2, -1) <= cs.comm_range**2) & ~eye
        deg = adj.sum(-1)
        W = np.where(adj | eye, 1.0 / (1 + deg)[..., None], 0.0)
        A = np.broadcast_to(np.eye(n), (B, n, n))
        for _ in range(cs.iterations):
            A = W @ A
        omega = np.einsum("bij,bjtxy->bitxy", A, omega)
        q = np.einsum("bij,bjtx->bitx", A, q)
        if pl.reward == "info_trace":
            per = np.trace(omega, axis1=-2, axis2=-1)
        else:
            C = np.linalg.inv(omega)
            per = -(C[..., 0, 0] + C[..., 1, 1])
        total += np.mean(np.sum(np.where(valid, per, 0), -1), -1)
    return total.reshape(P, S).mean(1)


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

    args_np = (np.asarray(trajs), belief, np.asarray(pos), np.asarray(U), sc)
    q_np = numpy_q(*args_np)
    max_rel = float(np.max(np.abs(q_np - np.asarray(q_jax)) / np.abs(q_np)))
    c = _median_time(lambda: numpy_q(*args_np), max(1, reps // 3))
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
        "results": rows,
        "q_evals_per_s": qps,
    }
    write_json(doc, args.out)
    return 0 if max_rel < 1e-3 else 1


if __name__ == "__main__":
    raise SystemExit(main())
