"""Decision latency of each policy, and closed-loop epoch time with and without planning.

Settings: the parking scenario at its defaults (3 UAVs, 4 targets, 50 samples, horizon 5, DE
16 x 10 per agent, all-at-once 8 per dimension).

**Decision latency.** The decision state is the fleet after a few base-policy epochs of a parking
trial (all targets in the initial views confirmed). For each policy, and for the planners with
``planner.fidelity = "tracker"`` (rows ``"<policy> (tracker)"``), the jitted decision function
is compiled once (compile seconds reported separately), then they are called round-robin,
``--repeats`` times each with fresh keys; each call is timed with ``block_until_ready``; the
median and the spread are reported (key ``results``).

**Epoch time.** A whole jitted 40-epoch trial of each policy
(:func:`jaxmtt.experiments.executor.trial_program`: sensing, tracking, consensus, OSPA and the
policy's decision every epoch) is compiled once, then trials ``1..--trial-repeats`` are run
round-robin over the policies; the trial time divided by the number of epochs is the epoch time,
``base`` being the epoch without planning (key ``epoch``).

Both are written to ``benchmarks/results/bench_decision.json``.

    python benchmarks/bench_decision.py [--quick] [--repeats N] [--trial-repeats N]
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import numpy as np
from _common import (
    compile_jitted,
    compiler_options,
    decision_state,
    metadata,
    parser,
    print_table,
    stats,
    time_interleaved,
    with_epochs,
    write_json,
)

from jaxmtt.config.toml_io import load_scenario
from jaxmtt.experiments.executor import scenario_numbers, trial_program, trial_truth
from jaxmtt.fleet import fleet_params
from jaxmtt.planning.policies import POLICY_NAMES, make_policy
from jaxmtt.sim.closed_loop import trial_key

#: Policies also timed with ``planner.fidelity = "tracker"`` (rows ``"<policy> (tracker)"``).
TRACKER_POLICIES = ("greedy", "agent-by-agent", "all-at-once", "nbo-agent-by-agent")


def decision_variants(scenario, tracker: bool = True) -> dict:
    """Row label -> (scenario, policy): every built-in policy, and the planners with the tracker
    fidelity (the same decision state; ``docs/planning.md``, "The tracker fidelity")."""
    out = {name: (scenario, name) for name in POLICY_NAMES}
    if tracker:
        pl = dataclasses.replace(scenario.planner, fidelity="tracker")
        sc_t = dataclasses.replace(scenario, planner=pl)
        out.update({f"{name} (tracker)": (sc_t, name) for name in TRACKER_POLICIES})
    return out


def time_policies(variants, state, params, repeats, options=None):
    """Compile every variant's decision, then time them round-robin with fresh keys."""
    calls, compile_s = {}, {}
    for label, (scenario, name) in variants.items():
        compiled, compile_s[label] = compile_jitted(
            make_policy(name, scenario), jax.random.PRNGKey(0), state, params, options=options
        )
        keys = itertools.count(1)
        calls[label] = lambda c=compiled, k=keys: c(jax.random.PRNGKey(next(k)), state, params)
    times = time_interleaved(calls, repeats)
    return [
        {"policy": label, "compile_s": compile_s[label], **stats(times[label], "ms")}
        for label in variants
    ]


def time_epochs(scenario, repeats, seed=0, options=None, policies=POLICY_NAMES):
    """Per-epoch time of whole jitted trials of each policy (base first), run round-robin."""
    epochs = scenario.sim.epochs
    calls, compile_s = {}, {}
    shape, numbers = scenario_numbers(scenario)
    truth = trial_truth(scenario, seed, 0)  # shared by every trial of parking (per_trial false)
    for name in policies:
        compiled, compile_s[name] = compile_jitted(
            trial_program(shape, name), trial_key(seed, 0), truth, numbers, options=options
        )
        trials = itertools.count(1)

        def call(c=compiled, trials=trials):
            k = next(trials)
            return c(trial_key(seed, k), trial_truth(scenario, seed, k), numbers)

        calls[name] = call
    times = time_interleaved(calls, repeats)
    rows = []
    for name in policies:
        t = np.asarray(times[name])
        rows.append(
            {
                "policy": name,
                "compile_s": compile_s[name],
                "trial_median_s": float(np.median(t)),
                **stats(t / epochs, "ms"),
            }
        )
    base = rows[list(policies).index("base")]["median_ms"]
    for r in rows:
        r["planning_ms_per_epoch"] = r["median_ms"] - base
    return {"epochs": epochs, "steps_per_epoch": scenario.sim.steps_per_epoch, "results": rows}


def main(argv=None) -> int:
    ap = parser("bench_decision", __doc__, repeats=20)
    ap.add_argument("--trial-repeats", type=int, default=5, help="timed trials per policy")
    args = ap.parse_args(argv)
    sc = load_scenario("parking")
    repeats, trial_repeats, sc_trial = args.repeats, args.trial_repeats, sc
    if args.quick:
        sc = dataclasses.replace(
            sc, planner=dataclasses.replace(sc.planner, samples=8, population=8, generations=2)
        )
        repeats, trial_repeats, sc_trial = (
            min(repeats, 3),
            min(trial_repeats, 2),
            with_epochs(sc, 3),
        )
    options = compiler_options(args.quick)
    state, _, _ = decision_state(sc, options=options)
    params = fleet_params(sc)
    rows = time_policies(decision_variants(sc), state, params, repeats, options)
    print_table(
        ["policy", "compile s", "median ms", "p10 ms", "p90 ms"],
        [[r["policy"], r["compile_s"], r["median_ms"], r["p10_ms"], r["p90_ms"]] for r in rows],
    )
    # --quick (a smoke test) times the closed loop of base and greedy only: 2 compiles, not 4
    epoch_policies = ("base", "greedy") if args.quick else POLICY_NAMES
    epoch = time_epochs(sc_trial, trial_repeats, options=options, policies=epoch_policies)
    decision_ms = {r["policy"]: r["median_ms"] for r in rows}
    for name in TRACKER_POLICIES:
        r = decision_ms[f"{name} (tracker)"] / decision_ms[name]
        print(f"{name}: tracker fidelity / information fidelity decision time {r:.1f}x")
    print(f"closed loop: {epoch['epochs']} epochs of {epoch['steps_per_epoch']} sensing steps")
    print_table(
        ["policy", "compile s", "trial s", "epoch ms", "p10 ms", "p90 ms", "planning ms",
         "decision ms"],
        [
            [r["policy"], r["compile_s"], r["trial_median_s"], r["median_ms"], r["p10_ms"],
             r["p90_ms"], r["planning_ms_per_epoch"], decision_ms[r["policy"]]]
            for r in epoch["results"]
        ],
    )  # fmt: skip
    config = {
        "scenario": sc.name,
        "planner": dataclasses.asdict(sc.planner),
        "epochs": sc_trial.sim.epochs,
        "trial_repeats": trial_repeats,
        "compiler_options": options,
    }
    doc = {**metadata("bench_decision", args.quick, config), "results": rows, "epoch": epoch}
    write_json(doc, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
