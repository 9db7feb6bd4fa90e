"""How the decision time grows with agents, targets, samples, DE population and horizon.

Each swept axis varies one setting of the parking scenario (3 UAVs, 4 targets, 50 samples,
horizon 5, DE 16 x 10 per agent, all-at-once 8 per dimension), the others at their defaults:

* ``agents`` (3, 6, 12, 24): the parking UAVs, then copies of their cameras started on a
  jittered grid near the parking starts (all within communication range over the horizon, so
  the planner stays on its shared-belief path), both rollout variants, ``agent-by-agent``
  (Algorithm 1: ``n`` DE searches in 2-D) and ``all-at-once`` (one DE in ``2n`` dimensions,
  population ``8 * 2n``, so both make the same number of Q evaluations);
* ``targets`` (4, 8, 16, 32, 64): the parking routes, then seeded random routes in the map;
  the tracker capacity (``tracker.max_tracks = 2K``, ``max_meas = K + 2``) and the planning
  belief (``planner.belief_tracks = K + 2``) grow with ``K``;
* ``samples`` (10 ... 400), ``population`` (8 ... 128, per agent) and ``horizon`` (1 ... 15):
  the planner settings.

Both variants are timed on every axis but ``population`` (agent-by-agent's per-agent DE
population; all-at-once's is tied to the joint dimension); ``--quick`` times all-at-once on the
agents axis only.

The decision instant is synthetic, and the same for every variant: every agent's table holds
all ``K`` targets as CONFIRMED tracks at their true positions (truth after 25 sensing steps),
agents at their starts -- the planning load of a fleet that tracks every target. (The decision
time does not depend on the numbers in the state: shapes are static and DE runs a fixed number
of generations; the one data-dependent branch, complete communication graph or not, is
recorded per point.) Each point is its own configuration, so it is compiled once (seconds
reported per point); then the points of an axis are timed round-robin (``--repeats`` rounds,
each call with a fresh key and ``block_until_ready``) so that load drift hits them alike.
The slope of log(time) against log(setting) is fitted per axis and variant.

Writes ``benchmarks/results/bench_scaling.json`` and ``benchmarks/results/scaling.png``.

``--swarm`` times instead the point where agents and targets grow together: the ``swarm``
built-in (24 UAVs x 64 targets, communication range 100 m, an incomplete graph, a planning
belief of the 8 nearest confirmed tracks) at the same kind of synthetic decision state, on the
forest of trial 0 of seed 0, for :data:`SWARM_VARIANTS`; it writes
``benchmarks/results/bench_scaling_swarm.json``.

    python benchmarks/bench_scaling.py [--quick] [--repeats N] [--axis agents,targets,...]
    python benchmarks/bench_scaling.py --swarm [--repeats N]
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    compile_jitted,
    compiler_options,
    metadata,
    parser,
    print_table,
    stats,
    write_json,
)

from jaxmtt.config import RouteConfig
from jaxmtt.config.toml_io import load_scenario
from jaxmtt.filters.jpda import MAX_EXACT_MEASUREMENTS
from jaxmtt.fleet import FleetState, fleet_params, initial_state
from jaxmtt.planning.policies import make_policy
from jaxmtt.tracks.management import empty_table
from jaxmtt.types import CONFIRMED, AgentState
from jaxmtt.world.forest import forest_circles, trial_forest_key
from jaxmtt.world.truth import generate_truth, trial_truth_key

AXES = ("agents", "targets", "samples", "population", "horizon")
VARIANTS = ("agent-by-agent", "all-at-once")

#: Full sweep: the values of each axis (the defaults of parking are 3, 4, 50, 16, 5).
FULL = {
    "agents": (3, 6, 12, 24),
    "targets": (4, 8, 16, 32, 64),
    "samples": (10, 50, 100, 200, 400),
    "population": (8, 16, 32, 64, 128),
    "horizon": (1, 2, 5, 10, 15),
}
#: --quick: two points per axis at tiny budgets.
QUICK = {
    "agents": (2, 3),
    "targets": (4, 8),
    "samples": (4, 8),
    "population": (4, 8),
    "horizon": (1, 2),
}
QUICK_PLANNER = {"samples": 8, "population": 8, "generations": 2, "horizon": 1}
#: Variants timed per axis. ``population`` is agent-by-agent's per-agent DE population; the
#: all-at-once population is tied to the joint dimension (``8 * 2n``), so it has no point there.
AXIS_VARIANTS = {
    "agents": VARIANTS,
    "targets": VARIANTS,
    "samples": VARIANTS,
    "population": ("agent-by-agent",),
    "horizon": VARIANTS,
}
#: --quick: both variants on the agents axis only (keeps the smoke test under a minute).
QUICK_AXIS_VARIANTS = {a: VARIANTS if a == "agents" else ("agent-by-agent",) for a in AXES}
WARM_STEPS = 25  #: sensing steps of truth before the synthetic decision instant
#: Policies timed on the ``swarm`` point (``--swarm``).
SWARM_VARIANTS = ("agent-by-agent", "greedy", "nbo-agent-by-agent")


def scaled_scenario(base, n_agents: int, n_targets: int, **planner):
    """``base`` (parking) with ``n_agents`` UAVs, ``n_targets`` route targets, planner overrides.

    Agents beyond the scenario's own cycle through its cameras and start on a jittered grid
    near the first start; targets beyond its routes walk seeded random routes inside the map.
    The tracker's capacity and the planning belief grow with the targets; the association is
    exact while ``max_meas`` <= ``MAX_EXACT_MEASUREMENTS``, else LBP (it plays no part in the
    decision).
    """
    rng = np.random.default_rng(0)
    agents = list(base.agents[:n_agents])
    cols = max(1, math.ceil(math.sqrt(n_agents)))
    x0, y0 = base.agents[0].start
    for i in range(len(agents), n_agents):
        a = base.agents[i % len(base.agents)]
        gx, gy = divmod(i, cols)
        start = (x0 + 12.0 * gx + rng.uniform(-3, 3), y0 + 12.0 * gy + rng.uniform(-3, 3))
        agents.append(dataclasses.replace(a, start=tuple(float(v) for v in start)))
    routes = list(base.truth.routes[:n_targets])
    (xa, xb), (ya, yb) = base.map.x_range, base.map.y_range
    while len(routes) < n_targets:
        p = rng.uniform([xa + 5, ya + 5], [xb - 5, yb - 5], size=(2, 2))
        routes.append(RouteConfig(start=tuple(map(float, p[0])), end=tuple(map(float, p[1]))))
    max_meas = max(base.tracker.max_meas, n_targets + 2)
    tracker = dataclasses.replace(
        base.tracker,
        max_tracks=max(base.tracker.max_tracks, 2 * n_targets),
        max_meas=max_meas,
        association="exact" if max_meas <= MAX_EXACT_MEASUREMENTS else "lbp",
    )
    pl = {"belief_tracks": max(base.planner.belief_tracks, n_targets + 2), **planner}
    return dataclasses.replace(
        base,
        name=f"{base.name}-{n_agents}a-{n_targets}t",
        agents=tuple(agents),
        truth=dataclasses.replace(base.truth, routes=tuple(routes)),
        tracker=tracker,
        planner=dataclasses.replace(base.planner, **pl),
    )


def synthetic_state(scenario) -> FleetState:
    """Every agent's table holds all targets as CONFIRMED tracks at their true positions."""
    tcfg, sim, tr = scenario.truth, scenario.sim, scenario.tracker
    truth = generate_truth(
        trial_truth_key(0, 0, tcfg.truth_seed, tcfg.per_trial),
        tcfg,
        scenario.map,
        WARM_STEPS,
        sim.dt,
    )
    K, n = scenario.num_targets, scenario.n_agents
    rng = np.random.default_rng(1)
    scale = rng.uniform(0.5, 2.0, K)
    t = empty_table(tr.max_tracks, tr.window)
    mean = jnp.concatenate([truth.pos[-1], truth.vel[-1]], axis=1).astype(jnp.float32)
    cov = jnp.asarray(np.diag([0.5, 0.5, 0.8, 0.8])[None] * scale[:, None, None], jnp.float32)
    t = t._replace(
        mean=t.mean.at[:K].set(mean),
        cov=t.cov.at[:K].set(cov),
        status=t.status.at[:K].set(CONFIRMED),
        history=t.history.at[:K].set(True),
        n_counted=t.n_counted.at[:K].set(tr.window),
        label=t.label.at[:K].set(jnp.arange(K, dtype=jnp.int32)),
    )
    tables = jax.tree.map(lambda a: jnp.broadcast_to(a, (n, *a.shape)), t)
    pos = jnp.asarray([a.start for a in scenario.agents], jnp.float32)
    agents = AgentState(pos=pos, theta=jnp.zeros(n, jnp.float32), vel=jnp.zeros((n, 2)))
    # with an undetected-target map ([search]): every agent's map at its prior
    maps = initial_state(scenario).search
    return FleetState(agents, tables, jnp.zeros(n, jnp.int32), jnp.zeros((n, 2), jnp.float32), maps)


def complete_graph(scenario) -> bool:
    """Whether the planner's shared-belief path applies (``jaxmtt.planning.fused``'s test)."""
    pos = np.array([a.start for a in scenario.agents])
    spread = np.sqrt(((pos[:, None] - pos[None]) ** 2).sum(-1)).max()
    tau = scenario.sim.dt * scenario.sim.steps_per_epoch
    reach = 2.0 * tau * scenario.planner.horizon * max(a.v_max for a in scenario.agents)
    return bool(
        scenario.consensus.iterations > 0 and spread + reach <= scenario.consensus.comm_range
    )


def q_evaluations(scenario, variant: str) -> int:
    """Candidate Q-values per decision (DE initial population + generations, per DE run)."""
    pl, n = scenario.planner, scenario.n_agents
    if variant == "all-at-once":
        return pl.all_at_once_population_per_dim * 2 * n * (pl.generations + 1)
    return n * pl.population * (pl.generations + 1)


def point_settings(axis: str, value: int, defaults: dict) -> dict:
    """``(n_agents, n_targets, planner overrides)`` of one point of an axis."""
    s = dict(defaults)
    s[axis] = value
    return s


def build(settings: dict, variant: str, base, cache: dict, options=None):
    """Compile one (settings, variant) point (cached: the default point is shared by axes)."""
    key = (tuple(sorted(settings.items())), variant)
    if key in cache:
        return cache[key]
    planner = {k: settings[k] for k in ("samples", "population", "horizon", "generations")}
    sc = scaled_scenario(base, settings["agents"], settings["targets"], **planner)
    state, params = synthetic_state(sc), fleet_params(sc)
    compiled, compile_s = compile_jitted(
        make_policy(variant, sc), jax.random.PRNGKey(0), state, params, options=options
    )
    point = {
        "scenario": sc,
        "call": lambda k, c=compiled, s=state, p=params: c(k, s, p),
        "info": {
            "variant": variant,
            **{k: settings[k] for k in ("agents", "targets", "samples", "population", "horizon")},
            "generations": settings["generations"],
            "belief_tracks": sc.planner.belief_tracks,
            "max_tracks": sc.tracker.max_tracks,
            "de_population": (
                sc.planner.all_at_once_population_per_dim * 2 * sc.n_agents
                if variant == "all-at-once"
                else sc.planner.population
            ),
            "q_evaluations": q_evaluations(sc, variant),
            "complete_graph": complete_graph(sc),
            "compile_s": compile_s,
        },
    }
    cache[key] = point
    return point


def time_round_robin(calls, repeats: int, budget_s: float) -> list[list[float]]:
    """Seconds per call of each ``call(key)``: one warm-up each, then ``repeats`` rounds over
    all of them (so that load drift hits them alike), each call with a fresh key and
    ``block_until_ready``; stops after the third round once ``budget_s`` is spent."""
    for call in calls:  # warm-up
        jax.block_until_ready(call(jax.random.PRNGKey(0)))
    times: list[list[float]] = [[] for _ in calls]
    t_start = time.perf_counter()
    for r in range(repeats):
        for i, call in enumerate(calls):
            k = jax.random.PRNGKey(r + 1)
            t0 = time.perf_counter()
            jax.block_until_ready(call(k))
            times[i].append(time.perf_counter() - t0)
        if r >= 2 and time.perf_counter() - t_start > budget_s:
            break
    return times


def fit_slope(x, y) -> float:
    """Least-squares slope of log(y) against log(x)."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def run_axis(axis, values, variants, defaults, base, cache, repeats, budget_s, options=None):
    """Compile the points of one axis, then time them round-robin."""
    points = []
    for v in values:
        for var in variants:
            t0 = time.perf_counter()
            points.append(build(point_settings(axis, v, defaults), var, base, cache, options))
            print(f"  {axis} = {v:>4} {var:>15}: built in {time.perf_counter() - t0:5.1f} s")
    times = time_round_robin([p["call"] for p in points], repeats, budget_s)
    rows = [{**p["info"], **stats(t, "ms")} for p, t in zip(points, times, strict=True)]
    slopes, local = {}, {}
    for var in variants:
        sel = [r for r in rows if r["variant"] == var]
        x, y = [r[axis] for r in sel], [r["median_ms"] for r in sel]
        slopes[var] = fit_slope(x, y)
        local[var] = [fit_slope(x[i : i + 2], y[i : i + 2]) for i in range(len(x) - 1)]
    return {
        "values": list(values),
        "variants": list(variants),
        "points": rows,
        "slopes": slopes,
        "local_slopes": local,
    }


def plot(doc, path: Path) -> None:
    """One log-log panel per axis: median decision time with p10-p90 bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    axes = list(doc["axes"])
    ncols = min(3, len(axes))
    nrows = math.ceil(len(axes) / ncols)
    fig, ax = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.5 * nrows), squeeze=False)
    for a in ax.flat[len(axes) :]:
        a.set_visible(False)
    for a, name in zip(ax.flat, axes, strict=False):
        res = doc["axes"][name]
        for var, marker in zip(res["variants"], ("o", "s"), strict=False):
            sel = [r for r in res["points"] if r["variant"] == var]
            x = np.array([r[name] for r in sel], float)
            y = np.array([r["median_ms"] for r in sel])
            lo = y - np.array([r["p10_ms"] for r in sel])
            hi = np.array([r["p90_ms"] for r in sel]) - y
            a.errorbar(
                x,
                y,
                yerr=[lo, hi],
                marker=marker,
                capsize=3,
                label=f"{var} (slope {res['slopes'][var]:.2f})",
            )
        x = np.array(res["values"], float)
        y0 = min(r["median_ms"] for r in res["points"])
        a.plot(x, y0 * x / x[0], "k:", lw=0.8, label="slope 1")
        a.set_xscale("log")
        a.set_yscale("log")
        a.set_xlabel(name)
        a.set_ylabel("decision time (ms)")
        a.set_xticks(x, [str(int(v)) for v in x])
        a.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        a.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        a.legend(fontsize=7)
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"decision time, {doc['device_kind']} ({doc['platform']})", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")


def run_swarm(repeats: int, budget_s: float, quick: bool, scenario: str = "swarm") -> dict:
    """Compile and time :data:`SWARM_VARIANTS` on the ``swarm`` built-in (``--swarm``).

    ``scenario``: a built-in name or a scenario file with the swarm's shape (e.g.
    ``docs/results/scenarios/swarm-search.toml``: the same decision with the search term).
    """
    sc = load_scenario(scenario)
    if quick:
        sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **QUICK_PLANNER))
    state = synthetic_state(sc)
    params = fleet_params(sc, map_circles=forest_circles(trial_forest_key(0, 0), sc.map))
    options = compiler_options(quick)
    points = []
    for var in SWARM_VARIANTS:
        compiled, compile_s = compile_jitted(
            make_policy(var, sc), jax.random.PRNGKey(0), state, params, options=options
        )
        print(f"  swarm {var:>18}: compiled in {compile_s:5.1f} s", flush=True)
        points.append((var, compiled, compile_s))
    calls = [lambda k, c=compiled: c(k, state, params) for _, compiled, _ in points]
    times = time_round_robin(calls, repeats, budget_s)
    pl = sc.planner
    rows = [
        {
            "variant": var,
            "agents": sc.n_agents,
            "targets": sc.num_targets,
            "q_evaluations": q_evaluations(sc, var) if var != "nbo-agent-by-agent" else None,
            "compile_s": compile_s,
            **stats(t, "ms"),
        }
        for (var, _, compile_s), t in zip(points, times, strict=True)
    ]
    return {
        "scenario": sc.name,
        "agents": sc.n_agents,
        "targets": sc.num_targets,
        "max_tracks": sc.tracker.max_tracks,
        "belief_tracks": pl.belief_tracks,
        "belief_select": pl.belief_select,
        "samples": pl.samples,
        "population": pl.population,
        "generations": pl.generations,
        "horizon": pl.horizon,
        "comm_range": sc.consensus.comm_range,
        "complete_graph": complete_graph(sc),
        "points": rows,
    }


def main(argv=None) -> int:
    ap = parser("bench_scaling", __doc__, repeats=10)
    ap.add_argument("--axis", default=",".join(AXES), help=f"comma-separated subset of {AXES}")
    ap.add_argument("--axis-budget", type=float, default=120.0, help="s of timed rounds per axis")
    ap.add_argument("--plot", default=None, help="PNG path (default: scaling.png next to --out)")
    ap.add_argument(
        "--scenario",
        default="swarm",
        help="with --swarm: the scenario (built-in or file; default swarm), e.g. "
        "docs/results/scenarios/swarm-search.toml for the decision with the search term",
    )
    ap.add_argument(
        "--swarm",
        action="store_true",
        help="time the swarm built-in (24 x 64) instead of the axes; "
        "writes bench_scaling_swarm.json unless --out is given",
    )
    args = ap.parse_args(argv)
    if args.swarm:
        repeats = min(args.repeats, 3) if args.quick else args.repeats
        t0 = time.perf_counter()
        res = run_swarm(repeats, 5.0 if args.quick else args.axis_budget, args.quick, args.scenario)
        print_table(
            ["variant", "compile s", "median ms", "p10 ms", "p90 ms"],
            [
                [r["variant"], r["compile_s"], r["median_ms"], r["p10_ms"], r["p90_ms"]]
                for r in res["points"]
            ],
        )
        config = {"repeats": repeats, "compiler_options": compiler_options(args.quick)}
        doc = {**metadata("bench_scaling", args.quick, config), "swarm": res}
        doc["wall_s"] = time.perf_counter() - t0
        default = str(Path(ap.get_default("out")).with_name("bench_scaling_swarm.json"))
        write_json(doc, default if args.out == ap.get_default("out") else args.out)
        return 0
    axes = [a.strip() for a in args.axis.split(",") if a.strip()]
    bad = [a for a in axes if a not in AXES]
    if bad:
        ap.error(f"unknown axis {bad}: choose from {AXES}")
    base = load_scenario("parking")
    pl = base.planner
    defaults = {
        "agents": base.n_agents,
        "targets": base.num_targets,
        "samples": pl.samples,
        "population": pl.population,
        "horizon": pl.horizon,
        "generations": pl.generations,
    }
    sweep, variants, repeats, budget = FULL, AXIS_VARIANTS, args.repeats, args.axis_budget
    if args.quick:
        sweep, variants, repeats, budget = QUICK, QUICK_AXIS_VARIANTS, min(repeats, 3), 5.0
        defaults.update(QUICK_PLANNER)
    cache: dict = {}
    results = {}
    t0 = time.perf_counter()
    for axis in axes:
        print(f"axis {axis}: {sweep[axis]}", flush=True)
        results[axis] = run_axis(
            axis,
            sweep[axis],
            variants[axis],
            defaults,
            base,
            cache,
            repeats,
            budget,
            compiler_options(args.quick),
        )
    wall = time.perf_counter() - t0
    rows = []
    for axis, res in results.items():
        for r in res["points"]:
            rows.append(
                [
                    axis,
                    r[axis],
                    r["variant"],
                    r["q_evaluations"],
                    r["compile_s"],
                    r["median_ms"],
                    r["p10_ms"],
                    r["p90_ms"],
                ]
            )
    print_table(
        ["axis", "value", "variant", "Q evals", "compile s", "median ms", "p10 ms", "p90 ms"],
        rows,
    )
    print_table(
        ["axis", *VARIANTS],
        [
            [a, *(f"{r['slopes'].get(v, float('nan')):.2f}" for v in VARIANTS)]
            for a, r in results.items()
        ],
    )
    config = {
        "scenario": base.name,
        "defaults": defaults,
        "sweep": {a: list(sweep[a]) for a in axes},
        "variants": {a: list(variants[a]) for a in axes},
        "all_at_once_population_per_dim": pl.all_at_once_population_per_dim,
        "fidelity": pl.fidelity,
        "decision_state": f"synthetic: all targets CONFIRMED at their truth after {WARM_STEPS} "
        "steps, agents at their starts",
        "repeats": repeats,
        "axis_budget_s": budget,
        "compiler_options": compiler_options(args.quick),
    }
    doc = {
        **metadata("bench_scaling", args.quick, config),
        "wall_s": wall,
        "compile_s_total": sum(p["info"]["compile_s"] for p in cache.values()),
        "axes": results,
    }
    out = write_json(doc, args.out)
    plot(doc, Path(args.plot) if args.plot else out.parent / "scaling.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
