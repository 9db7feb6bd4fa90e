"""The gradient optimiser against DE: the hard Q-value each reaches, and at what decision time.

**Decision states.** 200 (state, planning agent) pairs: the fleet after epochs 6, 7, ... of
base-policy trials of ``parking`` (2 trials x 34 epochs: 67 pairs, agents in turn), ``forest``
(67) and ``swarm`` (1 trial x 33 epochs x 2 agents: 66; a 24-UAV trial takes about 90 s to
simulate on the 2-core CPU). ``--quick``: 3 parking states, tiny budgets.

**The unit.** One agent-by-agent turn (:func:`jaxmtt.planning.policies.agent_turn`): the
planning agent's action maximised on its own belief and samples, the others flying their base
actions; q = the hard Q-value of the action found, minus the base action's (the turn's gain,
>= 0). The turn's key is the same for every optimiser, so every optimiser plans on the same
samples: the gains are paired by decision state.

**Optimisers.** ``"de"`` with ``planner.generations`` in ``DE_BUDGETS`` (3, 10, 20;
population 16, the default 10 among them), ``"gradient"`` with ``planner.gradient_steps`` in
``GRADIENT_BUDGETS`` (2, 5, 10; 2 starts: the base action and the action flown last, the
default 5 among them; and 5 steps from 4 starts, 2 of them uniform in the box), and
``"de+gradient"`` at the defaults. Each is compiled once per scenario
(compile seconds reported separately); its gains are those of one call per state; its
decision time is the median of ``--repeats`` calls on the first states, round-robin over the
optimisers (``block_until_ready``).

**Reported.** Per scenario and optimiser: median time per turn, mean and median gain; the
paired difference of the gain against DE's default (mean, 95 % interval over states, and the
fraction of states where it is higher); the gradient at DE's default time (the gradient budget
whose median time is nearest); and for each optimiser the least time among its budgets whose
median gain reaches DE's default median gain (None: no budget does).

    python benchmarks/bench_gradient.py [--quick] [--repeats N]
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from _common import (
    compile_jitted,
    metadata,
    parser,
    print_table,
    state_at,
    stats,
    time_interleaved,
    with_epochs,
    write_json,
)

from jaxmtt.config.toml_io import load_scenario
from jaxmtt.experiments.stats import mean_ci95
from jaxmtt.fleet import fleet_params
from jaxmtt.planning.policies import agent_turn, base_policy_decide, make_policy
from jaxmtt.sim.closed_loop import simulate, trial_key
from jaxmtt.world.forest import forest_circles, forest_key

DE_BUDGETS = (3, 10, 20)
GRADIENT_BUDGETS = (2, 5, 10)
#: (scenario, trials, first epoch, agents per state, states)
WORLDS = (("parking", 2, 6, 1, 67), ("forest", 2, 6, 1, 67), ("swarm", 1, 7, 2, 66))


def variants(sc, quick: bool) -> dict:
    """Optimiser label -> scenario with that optimiser and budget."""

    def with_planner(**kw):
        return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **kw))

    de_b, gr_b = ((1, 3), (1, 3)) if quick else (DE_BUDGETS, GRADIENT_BUDGETS)
    out = {f"de g={g}": with_planner(optimizer="de", generations=g) for g in de_b}
    out |= {f"gradient s={s}": with_planner(optimizer="gradient", gradient_steps=s) for s in gr_b}
    if not quick:  # twice the starts (2 of them uniform in the box), the default steps
        out["gradient s=5 k=4"] = with_planner(optimizer="gradient", gradient_starts=4)
    out["de+gradient"] = with_planner(optimizer="de+gradient")
    return out


def trial_params(sc, t: int):
    """The fleet parameters of trial ``t`` (seed 0): with a random forest, its circles."""
    if getattr(sc.map, "forest", None) is None:
        return fleet_params(sc)
    return fleet_params(sc, map_circles=forest_circles(forest_key(trial_key(0, t)), sc.map))


def decision_pairs(sc, trials: int, first: int, per_state: int, count: int):
    """``count`` (state, agent, params) triples from base-policy trials (stacked on axis 0)."""
    run = jax.jit(lambda k: simulate(k, sc, make_policy("base", sc)))
    n = len(sc.agents)
    states, agents, params = [], [], []
    for t in range(trials):
        res = run(trial_key(0, t))
        p = trial_params(sc, t)
        for e in range(first, sc.sim.epochs):
            st = state_at(res, e)
            for j in range(per_state):
                states.append(st)
                params.append(p)
                agents.append((len(agents) * 7 + j) % n)
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs[:count])  # noqa: E731
    return stack(states), jnp.asarray(agents[:count], jnp.int32), stack(params)


def turn_fn(sc):
    """One agent-by-agent turn from the base actions: ``(key, state, agent, params) -> gain``."""

    def turn(key, state, agent, params):
        base_u = base_policy_decide(sc)(None, state, params)
        _, q0, q1 = agent_turn(key, state, params, sc, base_u, agent)
        return q1 - q0

    return turn


def _ci(x):
    m, h = mean_ci95(np.asarray(x, float))
    return float(m), float(h)


def world(name, trials, first, per_state, count, quick, repeats):
    sc = load_scenario(name)
    if quick:
        sc = with_epochs(sc, 8)
        trials, first, per_state, count = 1, 5, 1, 3
    states, agents, params = decision_pairs(sc, trials, first, per_state, count)
    key = jax.random.PRNGKey(0)

    def args_of(i):
        at = lambda t: jax.tree.map(lambda a: a[i], t)  # noqa: E731
        return jax.random.fold_in(key, i), at(states), agents[i], at(params)

    rows, calls = {}, {}
    for label, v in variants(sc, quick).items():
        fn, compile_s = compile_jitted(turn_fn(v), *args_of(0))
        gains = np.array([float(fn(*args_of(i))) for i in range(count)])
        rows[label] = {"compile_s": compile_s, "gain": gains}
        calls[label] = (fn, [args_of(i) for i in range(3)])
    cycle = {k: iter(range(10**9)) for k in calls}

    def call(label):
        fn, args = calls[label]
        return lambda: fn(*args[next(cycle[label]) % len(args)])

    times = time_interleaved({k: call(k) for k in calls}, repeats)
    ref_label = "de g=3" if quick else "de g=10"
    ref = rows[ref_label]["gain"]
    out = {}
    for label, r in rows.items():
        g = r["gain"]
        d_mean, d_half = _ci(g - ref)
        out[label] = {
            "time": stats(times[label]),
            "compile_s": r["compile_s"],
            "gain_mean": float(np.mean(g)),
            "gain_median": float(np.median(g)),
            "gain_minus_de_default": {"mean": d_mean, "ci95_half": d_half},
            "fraction_above_de_default": float(np.mean(g > ref + 1e-6 * np.abs(ref))),
            "fraction_below_de_default": float(np.mean(g < ref - 1e-6 * np.abs(ref))),
        }
    t_ref = out[ref_label]["time"]["median_ms"]
    grads = [k for k in out if k.startswith("gradient")]
    at_de_time = min(grads, key=lambda k: abs(out[k]["time"]["median_ms"] - t_ref))
    target = out[ref_label]["gain_median"]
    reach = {}
    for family in ("de", "gradient"):
        ok = [k for k in out if k.startswith(family + " ") and out[k]["gain_median"] >= target]
        best = min(ok, key=lambda k: out[k]["time"]["median_ms"]) if ok else None
        reach[family] = {
            "budget": best,
            "median_ms": out[best]["time"]["median_ms"] if best else None,
        }
    return {
        "states": count,
        "reference": ref_label,
        "optimisers": out,
        "gradient_at_de_default_time": at_de_time,
        "time_to_reach_de_default_median_gain": reach,
    }


def main() -> None:
    ap = parser("bench_gradient", __doc__, repeats=15)
    names = [w[0] for w in WORLDS]
    ap.add_argument("--worlds", default=None, help=f"comma-separated subset of {names}")
    args = ap.parse_args()
    chosen = args.worlds.split(",") if args.worlds else names[:1] if args.quick else names
    bad = sorted(set(chosen) - set(names))
    if bad:
        ap.error(f"--worlds: {bad} not among {names}")
    worlds = [w for w in WORLDS if w[0] in chosen]
    results = {}
    for w in worlds:
        results[w[0]] = world(*w, args.quick, 3 if args.quick else args.repeats)
        res = results[w[0]]
        print(f"\n{w[0]}: {res['states']} decision states, reference {res['reference']}")
        print_table(
            ["optimiser", "median ms", "compile s", "mean gain", "median gain", "Δ vs DE default"],
            [
                [
                    k,
                    f"{o['time']['median_ms']:.1f}",
                    f"{o['compile_s']:.1f}",
                    f"{o['gain_mean']:.3f}",
                    f"{o['gain_median']:.3f}",
                    f"{o['gain_minus_de_default']['mean']:+.3f} ± "
                    f"{o['gain_minus_de_default']['ci95_half']:.3f}",
                ]
                for k, o in res["optimisers"].items()
            ],
        )
        print(
            "time to reach DE default's median gain:", res["time_to_reach_de_default_median_gain"]
        )
    config = {"de_budgets": DE_BUDGETS, "gradient_budgets": GRADIENT_BUDGETS, "worlds": WORLDS}
    write_json({**metadata("bench_gradient", args.quick, config), "results": results}, args.out)


if __name__ == "__main__":
    main()
