"""One JPDA scan, ours (jitted JAX) against Stone Soup, and one sensing step of the fleet.

(a) **JPDA scan** with ``n`` tracks and ``n`` measurements, ``n`` in ``--sizes`` (default 4 to
32). Problems are built like a tracker sees them: targets uniform in a square whose side grows
with ``sqrt(n)`` (constant density, ``--density`` targets per m^2), each track's prior a noisy
estimate of its target one sensing step (0.2 s) earlier, measurements of the detected targets
(``P_D`` = 0.9) with the camera's ``R`` noise (range-bearing covariance of the paper at 10 m),
the rest of the ``n`` measurement slots uniform clutter; the tracker's chi-square gate
(``P_G`` = 0.999) leaves most pairs gated out. Our variants (float32, each ``jax.jit``-compiled
once per size, compile seconds separate):

* ``ours_exact_marginals`` -- :func:`jaxmtt.filters.jpda.marginals_exact` on the log-weights
  (dynamic programme over ``2^n`` subsets: run only up to ``EXACT_HARD_LIMIT`` = 16; larger
  sizes are recorded as infeasible);
* ``ours_lbp_marginals`` -- :func:`jaxmtt.filters.jpda.marginals_lbp` (20 sweeps, the tracker's
  default);
* ``ours_scan_exact`` / ``ours_scan_lbp`` -- the tracker's JPDA path from the priors: Kalman
  prediction, gate, :func:`~jaxmtt.filters.jpda.association_probabilities`, and
  :func:`~jaxmtt.filters.jpda.jpda_update` of every track.

(b) **Stone Soup** on the same problems, same run, interleaved with ours, through the adapter
shared with ``tests/test_jpda.py`` (``tests/references/stonesoup_jpda.py``):
``stonesoup_jpda`` = ``JPDA(PDAHypothesiser).associate`` (prediction, gating, enumeration of
the joint hypotheses) followed by ``KalmanUpdater`` on every hypothesis and ``gm_reduce_single``
per track (the same work as ``ours_scan_exact``); ``stonesoup_lbp`` = the same with
``JPDAwithLBP``. ``JPDA`` enumerates the product of every track's gated hypotheses, so it is
time-boxed: its first call at a size is timed alone; if it exceeds ``--ss-budget`` seconds the
size is recorded as time-boxed (with that one call's time) and larger sizes are skipped; a call
predicted (from the product size and the rate measured at the previous size) to exceed
``--ss-probe`` budgets is not even made, and recorded as skipped with the prediction.
The ratio ours / Stone Soup (median times) is reported per size. On one problem our marginals
and posteriors are checked equal to Stone Soup's (float64 and the timed float32).

(c) **Sensing step of the fleet** at the paper's settings (parking, 3 UAVs, 4 targets): the
closed loop's :func:`jaxmtt.sim.closed_loop.sensing_step` (move, measure, track, consensus),
jitted, per call, after 25 steps of warm-up (targets confirmed), exact and LBP association.

    python benchmarks/bench_tracker.py [--quick] [--repeats N] [--sizes 4,8,...] [--out PATH]
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    compile_jitted,
    metadata,
    parser,
    print_table,
    stats,
    time_interleaved,
    timed_call,
    write_json,
)
from references.stonesoup_jpda import StoneSoupScan

from jaxmtt.config import TrackerConfig
from jaxmtt.config.toml_io import load_scenario
from jaxmtt.filters import jpda
from jaxmtt.filters.kalman import innovation, predict
from jaxmtt.fleet import fleet_params, initial_state
from jaxmtt.models.motion import H_POS, ncv_matrices
from jaxmtt.sensors.camera import noise_cov
from jaxmtt.sim.closed_loop import sensing_step
from jaxmtt.types import CONFIRMED
from jaxmtt.world.truth import generate_truth, trial_truth_key

DT = 0.2  #: sensing step (s), the paper's 5 Hz
SIGMA_A = 1.0  #: NCV acceleration noise of the trackers (parking scenario)
OURS = ("ours_exact_marginals", "ours_lbp_marginals", "ours_scan_exact", "ours_scan_lbp")
THEIRS = ("stonesoup_jpda", "stonesoup_lbp")
INFEASIBLE = "infeasible (2^n subsets)"


# --------------------------------------------------------------------------------------------
# Problems
# --------------------------------------------------------------------------------------------


def camera_R() -> np.ndarray:
    """The paper's camera covariance (alpha 0.12, the middle UAV) for a target 10 m away."""
    ang = math.radians(30.0)
    return np.asarray(
        noise_cov(jnp.zeros(2), 10.0 * jnp.array([math.cos(ang), math.sin(ang)]), 0.12, 2.0),
        float,
    )


def make_problem(n: int, seed: int, density: float, p_d: float = 0.9) -> dict[str, np.ndarray]:
    """``n`` tracks and ``n`` measurements (detections + clutter), float64 numpy arrays."""
    rng = np.random.default_rng(seed)
    side = math.sqrt(n / density)
    pos0 = rng.uniform(0.0, side, (n, 2))
    vel0 = rng.normal(0.0, 1.5, (n, 2))
    truth0 = np.concatenate([pos0, vel0], 1)  # (x, y, vx, vy)
    F, Q = ncv_matrices(DT, SIGMA_A)
    truth1 = truth0 @ F.T + rng.multivariate_normal(np.zeros(4), Q, n)
    var = np.concatenate([rng.uniform(0.2, 0.6, (n, 2)), rng.uniform(0.3, 1.0, (n, 2))], 1)
    cov = np.stack([np.diag(v) for v in var])  # a track after a few scans
    mean = truth0 + rng.normal(size=(n, 4)) * np.sqrt(var)
    R = camera_R()
    det = rng.random(n) < p_d
    z_det = truth1[det, :2] + rng.multivariate_normal(np.zeros(2), R, int(det.sum()))
    z_clutter = rng.uniform(0.0, side, (n - int(det.sum()), 2))
    z = rng.permutation(np.concatenate([z_det, z_clutter]))
    return {"mean": mean, "cov": cov, "z": z, "R": R, "side": side}


def scan_fn(cfg: TrackerConfig, method: str, dtype=jnp.float32):
    """The tracker's JPDA path for ``(mean, cov, z, R)`` of all tracks: beta, mean, cov."""
    F, Q = (jnp.asarray(a, dtype) for a in ncv_matrices(DT, SIGMA_A))
    H = jnp.asarray(H_POS, dtype)
    thr = jpda.gate_threshold(cfg.p_g)

    def scan(mean, cov, z, R):
        t, m = mean.shape[0], z.shape[0]
        tv, mv = jnp.ones(t, bool), jnp.ones(m, bool)
        mean, cov = jax.vmap(predict, in_axes=(0, 0, None, None))(mean, cov, F, Q)
        z_pred, S = jax.vmap(innovation, in_axes=(0, 0, None, None))(mean, cov, H, R)
        gated, log_lik = jpda.gate(z_pred, S, z, tv, mv, thr)
        beta = jpda.association_probabilities(
            log_lik,
            gated,
            tv,
            p_d=cfg.p_d,
            p_g=cfg.p_g,
            clutter_density=cfg.clutter_density,
            method=method,
            lbp_iterations=cfg.lbp_iterations,
        )
        upd = jax.vmap(jpda.jpda_update, in_axes=(0, 0, None, 0, None, None))
        return (beta, *upd(mean, cov, z, beta, R, H))

    return scan


def log_weights_fn(cfg: TrackerConfig):
    """Predicted gate and association log-weights ``[T, M + 1]`` (inputs of the marginals)."""
    F, Q = (jnp.asarray(a, jnp.float32) for a in ncv_matrices(DT, SIGMA_A))
    H = jnp.asarray(H_POS, jnp.float32)
    thr = jpda.gate_threshold(cfg.p_g)

    def weights(mean, cov, z, R):
        tv, mv = jnp.ones(mean.shape[0], bool), jnp.ones(z.shape[0], bool)
        mean, cov = jax.vmap(predict, in_axes=(0, 0, None, None))(mean, cov, F, Q)
        z_pred, S = jax.vmap(innovation, in_axes=(0, 0, None, None))(mean, cov, H, R)
        gated, log_lik = jpda.gate(z_pred, S, z, tv, mv, thr)
        lw = jpda.association_log_weights(
            log_lik, gated, tv, p_d=cfg.p_d, p_g=cfg.p_g, clutter_density=cfg.clutter_density
        )
        return gated, lw

    return weights


# --------------------------------------------------------------------------------------------
# Stone Soup
# --------------------------------------------------------------------------------------------


def stonesoup_scan(prob: dict[str, np.ndarray], cfg: TrackerConfig, lbp: bool) -> StoneSoupScan:
    """Stone Soup's JPDA (or JPDAwithLBP) scan on a problem: associate, update, reduce."""
    return StoneSoupScan(
        prob["mean"],
        prob["cov"],
        prob["z"],
        prob["R"],
        dt=DT,
        q=SIGMA_A**2,
        p_d=cfg.p_d,
        p_g=cfg.p_g,
        clutter_density=cfg.clutter_density,
        lbp=lbp,
    )


# --------------------------------------------------------------------------------------------
# (a) + (b)
# --------------------------------------------------------------------------------------------


def ambiguous_problem(n: int, density: float, cfg: TrackerConfig, min_ambiguous: int = 2):
    """The first seeded ``n x n`` problem in which >= ``min_ambiguous`` tracks have two or more
    measurements with a probability above 0.05 (our exact marginals; Stone Soup checks them)."""
    weights = jax.jit(log_weights_fn(cfg))
    for seed in range(1000):
        prob = make_problem(n, seed=seed, density=density)
        lw = weights(*(jnp.asarray(prob[k], jnp.float32) for k in ("mean", "cov", "z", "R")))[1]
        beta = np.asarray(jpda.marginals_exact(lw))
        if ((beta[:, 1:] > 0.05).sum(1) >= 2).sum() >= min_ambiguous:
            return seed, prob
    raise RuntimeError("no ambiguous problem found")


def check_equal(prob, cfg: TrackerConfig) -> dict[str, float]:
    """Max absolute differences of our beta / posteriors from Stone Soup's on one problem."""
    ss_beta, ss_mean, ss_cov = stonesoup_scan(prob, cfg, lbp=False).arrays()
    ss_lbp, _, _ = stonesoup_scan(prob, cfg, lbp=True).arrays()
    out = {}
    args = (prob["mean"], prob["cov"], prob["z"], prob["R"])
    with jax.enable_x64(True):
        beta, mean, cov = (
            np.asarray(a)
            for a in jax.jit(scan_fn(cfg, "exact", jnp.float64))(*(jnp.asarray(a) for a in args))
        )
    out["beta_exact_float64"] = float(np.abs(beta - ss_beta).max())
    out["mean_float64"] = float(np.abs(mean - ss_mean).max())
    out["cov_float64"] = float(np.abs(cov - ss_cov).max())
    f32 = tuple(jnp.asarray(a, jnp.float32) for a in args)
    beta32 = np.asarray(jax.jit(scan_fn(cfg, "exact"))(*f32)[0])
    out["beta_exact_float32"] = float(np.abs(beta32 - ss_beta).max())
    lbp32 = np.asarray(jax.jit(scan_fn(cfg, "lbp"))(*f32)[0])
    out["beta_lbp_float32_vs_stonesoup_lbp"] = float(np.abs(lbp32 - ss_lbp).max())
    out["beta_stonesoup_lbp_vs_exact"] = float(np.abs(ss_lbp - ss_beta).max())
    out["ambiguous_tracks"] = int(((ss_beta[:, 1:] > 0.05).sum(1) >= 2).sum())
    return out


def bench_size(n, args, cfg, ss_state):
    """Time every variant on the ``n x n`` problem (interleaved rounds); one row of the table.

    ``ss_state`` carries Stone Soup JPDA's measured seconds per joint-hypothesis term from one
    size to the next (``"rate"``) and whether it has been given up (``"skip"``).
    """
    prob = make_problem(n, seed=n, density=args.density)
    f32 = tuple(jnp.asarray(prob[k], jnp.float32) for k in ("mean", "cov", "z", "R"))
    gated, log_w = jax.jit(log_weights_fn(cfg))(*f32)
    gated = np.asarray(gated)
    product = float(np.prod(1.0 + gated.sum(1).astype(float)))  # JPDA's enumeration size
    row = {
        "size": n,
        "tracks": n,
        "measurements": n,
        "side_m": prob["side"],
        "gated_pairs": int(gated.sum()),
        "gated_fraction": float(gated.mean()),
        "jpda_product_terms": product,
        "variants": {k: {"status": INFEASIBLE} for k in OURS},
    }
    calls = {}  # name -> (prepare, run): prepare() is untimed, run(prepared) is timed
    compile_s = {}
    if n <= jpda.EXACT_HARD_LIMIT:
        c, compile_s["ours_exact_marginals"] = compile_jitted(jpda.marginals_exact, log_w)
        calls["ours_exact_marginals"] = (None, lambda _, c=c: c(log_w))
    lbp = jax.jit(lambda lw: jpda.marginals_lbp(lw, iterations=cfg.lbp_iterations))
    c, compile_s["ours_lbp_marginals"] = compile_jitted(lbp, log_w)
    calls["ours_lbp_marginals"] = (None, lambda _, c=c: c(log_w))
    for method in ("exact", "lbp"):
        if method == "exact" and n > jpda.EXACT_HARD_LIMIT:
            continue
        name = f"ours_scan_{method}"
        c, compile_s[name] = compile_jitted(scan_fn(cfg, method), *f32)
        calls[name] = (None, lambda _, c=c: c(*f32))

    budget = args.ss_budget
    for name, use_lbp in (("stonesoup_jpda", False), ("stonesoup_lbp", True)):
        if not use_lbp and ss_state.get("skip"):
            row["variants"][name] = {
                "status": f"skipped (a smaller size exceeded the {budget:g} s budget)"
            }
            continue
        pred = ss_state["rate"] * product if not use_lbp and "rate" in ss_state else None
        if pred is not None and pred > args.ss_probe * budget:
            row["variants"][name] = {
                "status": f"skipped (predicted {pred:.3g} s per call for {product:.3g} joint "
                f"hypothesis terms > {budget:g} s budget)",
                "predicted_s": pred,
            }
            ss_state["skip"] = True
            continue
        ss = stonesoup_scan(prob, cfg, lbp=use_lbp)
        first = timed_call(ss)  # untimed warm-up; also the time-box test
        if first > budget:
            row["variants"][name] = {
                "status": f"time-boxed (one call took {first:.3g} s > {budget:g} s budget)",
                "single_call_s": first,
            }
            if pred is not None:
                row["variants"][name]["predicted_s"] = pred
            ss_state["skip"] = ss_state.get("skip") or not use_lbp
            continue
        calls[name] = (ss.tracks, lambda tracks, ss=ss: ss(tracks))  # fresh tracks per call

    for prep, run in calls.values():  # warm-up of ours (Stone Soup's was made above)
        if prep is None:
            jax.block_until_ready(run(None))
    times: dict[str, list[float]] = {k: [] for k in calls}
    t_start = time.perf_counter()
    for r in range(args.repeats):
        for name, (prep, run) in calls.items():
            arg = None if prep is None else prep()
            times[name].append(timed_call(lambda run=run, arg=arg: run(arg)))
        if r + 1 >= args.min_repeats and time.perf_counter() - t_start > args.size_budget:
            break
    for name, t in times.items():
        row["variants"][name] = {"status": "ok", **stats(t, "ms")}
        if name in compile_s:
            row["variants"][name]["compile_s"] = compile_s[name]
    row["variants"] = {k: row["variants"][k] for k in (*OURS, *THEIRS)}
    if "stonesoup_jpda" in times:
        ss_state["rate"] = float(np.median(times["stonesoup_jpda"])) / product
    v = row["variants"]

    def ratio(ours, theirs):
        if v[ours]["status"] == "ok" and v[theirs]["status"] == "ok":
            return v[ours]["median_ms"] / v[theirs]["median_ms"]
        return None

    row["ratio_ours_over_stonesoup"] = {
        "exact": ratio("ours_scan_exact", "stonesoup_jpda"),
        "lbp": ratio("ours_scan_lbp", "stonesoup_lbp"),
    }
    return row


# --------------------------------------------------------------------------------------------
# (c) sensing step of the fleet
# --------------------------------------------------------------------------------------------


def _step_fn(sc, params):
    def step(key, state, pos, exists):
        return sensing_step(key, state, pos, exists, params, sc)

    return step


def bench_sensing_step(repeats: int, warm_steps: int = 25) -> dict:
    """Jitted ``sensing_step`` of the parking fleet (exact and LBP association), per call."""
    base = load_scenario("parking")
    truth = generate_truth(
        trial_truth_key(0, 0, base.truth.truth_seed, base.truth.per_trial),
        base.truth,
        base.map,
        warm_steps + 1,
        base.sim.dt,
    )
    fns, comp, confirmed = {}, {}, {}
    for method in ("exact", "lbp"):
        sc = dataclasses.replace(
            base, tracker=dataclasses.replace(base.tracker, association=method)
        )
        params = fleet_params(sc)
        state = initial_state(sc)
        step = _step_fn(sc, params)
        key = jax.random.PRNGKey(0)
        c, comp[method] = compile_jitted(step, key, state, truth.pos[1], truth.exists[1])
        for s in range(1, warm_steps + 1):  # hovering agents: the targets in view get confirmed
            state = c(jax.random.fold_in(key, s), state, truth.pos[s], truth.exists[s])
        confirmed[method] = np.asarray(jnp.sum(state.tables.status == CONFIRMED, -1)).tolist()
        s = warm_steps + 1
        fns[method] = lambda c=c, state=state, s=s, key=key: c(
            jax.random.fold_in(key, s), state, truth.pos[s], truth.exists[s]
        )
    times = time_interleaved(fns, repeats)
    return {
        "scenario": base.name,
        "agents": base.n_agents,
        "targets": base.num_targets,
        "max_tracks": base.tracker.max_tracks,
        "max_meas": base.tracker.max_meas,
        "consensus_iterations": base.consensus.iterations,
        "warm_steps": warm_steps,
        "confirmed_tracks_per_agent": confirmed,
        "results": {m: {**stats(times[m], "ms"), "compile_s": comp[m]} for m in fns},
    }


# --------------------------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = parser("bench_tracker", __doc__, repeats=20)
    ap.add_argument("--sizes", default="4,8,12,16,24,32", help="tracks = measurements per scan")
    ap.add_argument("--density", type=float, default=0.01, help="targets per m^2")
    ap.add_argument("--ss-budget", type=float, default=3.0, help="max s per Stone Soup call")
    ap.add_argument(
        "--ss-probe",
        type=float,
        default=10.0,
        help="measure one Stone Soup JPDA call predicted up to this many budgets (else skip)",
    )
    ap.add_argument("--size-budget", type=float, default=30.0, help="s of timed rounds per size")
    ap.add_argument("--min-repeats", type=int, default=3)
    ap.add_argument("--check-size", type=int, default=8, help="size of the Stone Soup check")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.quick:
        sizes, args.repeats, args.min_repeats = [4, 8, 24], min(args.repeats, 3), 2
        args.size_budget = min(args.size_budget, 3.0)
    cfg = load_scenario("parking").tracker

    seed, prob = ambiguous_problem(args.check_size, args.density, cfg)
    check = {"size": args.check_size, "seed": seed, **check_equal(prob, cfg)}
    print(f"Stone Soup check on a {args.check_size} x {args.check_size} problem: {check}")

    rows, ss_state = [], {}
    for n in sizes:
        rows.append(bench_size(n, args, cfg, ss_state))
        print(f"size {n} done", flush=True)

    def cell(row, k):
        v = row["variants"][k]
        if v["status"] == "ok":
            return f"{v['median_ms']:.3g}"
        if "single_call_s" in v:
            return f"time-boxed ({1e3 * v['single_call_s']:.3g} once)"
        if "predicted_s" in v:
            return f"skipped (~{1e3 * v['predicted_s']:.2g})"
        return v["status"].split(" (")[0]

    print_table(
        ["T x M", "gated", "JPDA terms", *OURS, *THEIRS, "exact ours/SS", "LBP ours/SS"],
        [
            [
                f"{r['size']}x{r['size']}",
                r["gated_pairs"],
                f"{r['jpda_product_terms']:.3g}",
                *(cell(r, k) for k in (*OURS, *THEIRS)),
                *(
                    "-" if x is None else f"{x:.3g}"
                    for x in r["ratio_ours_over_stonesoup"].values()
                ),
            ]
            for r in rows
        ],
    )
    step = bench_sensing_step(args.repeats)
    print_table(
        ["sensing step (parking, 3 UAVs)", "compile s", "median ms", "p10 ms", "p90 ms"],
        [
            [m, r["compile_s"], r["median_ms"], r["p10_ms"], r["p90_ms"]]
            for m, r in step["results"].items()
        ],
    )
    config = {
        "sizes": sizes,
        "density_per_m2": args.density,
        "dt_s": DT,
        "sigma_a": SIGMA_A,
        "p_d": cfg.p_d,
        "p_g": cfg.p_g,
        "clutter_density": cfg.clutter_density,
        "lbp_iterations": cfg.lbp_iterations,
        "exact_hard_limit": jpda.EXACT_HARD_LIMIT,
        "dtype": "float32",
        "stonesoup_budget_s": args.ss_budget,
        "stonesoup_probe_factor": args.ss_probe,
        "size_budget_s": args.size_budget,
        "repeats": args.repeats,
    }
    doc = {
        **metadata("bench_tracker", args.quick, config),
        "stonesoup_version": _stonesoup_version(),
        "check": check,
        "scan": rows,
        "sensing_step": step,
    }
    write_json(doc, args.out)
    ok = check["beta_exact_float64"] < 1e-9 and check["beta_exact_float32"] < 1e-4
    return 0 if ok else 1


def _stonesoup_version() -> str:
    from importlib.metadata import version

    return version("stonesoup")


if __name__ == "__main__":
    raise SystemExit(main())
