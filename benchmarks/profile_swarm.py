"""Where a `swarm` trial's time goes: each piece of the closed loop jitted and timed apart.

A realistic fleet state is made first: the base policy's closed loop is run, sensing step by
sensing step, for ``--warm-epochs`` epochs of trial 0 (truth, forest and keys of the experiment's
trial 0). Then every piece of one sensing step (the agents' motion and the occlusion of the
targets, the cameras, the trackers and the parts of one tracker step, the graph, the consensus)
and of one epoch's end (OSPA, the policy) is compiled on that state and timed, round-robin over
the pieces, medians over ``--repeats``; the whole trial is timed last (its own compiled program,
the one ``jaxmtt run`` uses, truth and forest drawing included). The per-trial cost of a piece
is its median times its calls per trial (200 sensing steps, 40 epochs).

Writes ``benchmarks/results/profile_swarm.json``.
"""

from __future__ import annotations

import time
from functools import partial

import _common
import jax
import jax.numpy as jnp
import numpy as np

from jaxmtt.config import load_scenario
from jaxmtt.consensus import cap_degree, consensus, proximity_graph
from jaxmtt.experiments.executor import scenario_numbers, trial_program, trial_truth
from jaxmtt.filters import jpda
from jaxmtt.filters.kalman import innovation, predict
from jaxmtt.fleet import fleet_params, initial_state, observe_track_fuse, on_active_slots
from jaxmtt.models.motion import H_POS, agent_step
from jaxmtt.planning.policies import make_policy
from jaxmtt.sensors.camera import measure, noise_cov_batch
from jaxmtt.sim.closed_loop import fleet_ospa, sensing_step, trial_compiler_options, trial_key
from jaxmtt.tracks.management import birth, confirm_and_delete, record_scan
from jaxmtt.tracks.tracker import LBP_ROWS, tracker_step
from jaxmtt.world.forest import forest_circles, forest_key
from jaxmtt.world.occlusion import occluded_batch
from jaxmtt.world.truth import generate_truth, truth_key


def _warm_state(sc, truth, params, decide, epochs, seed):
    """The fleet state after ``epochs`` epochs of the base policy's closed loop (trial 0)."""
    step = jax.jit(lambda k, st, tp, te: sensing_step(k, st, tp, te, params, sc))
    pol = jax.jit(lambda k, st: decide(k, st, params).astype(jnp.float32))
    state = initial_state(sc)
    keys = jax.random.split(trial_key(seed, 0), sc.sim.epochs)
    steps = sc.sim.steps_per_epoch
    for e in range(epochs):
        k_sense, k_pol = jax.random.split(keys[e])
        for j, kk in enumerate(jax.random.split(k_sense, steps)):
            s = e * steps + j + 1
            state = step(kk, state, truth.pos[s], truth.exists[s])
        state = state._replace(control=pol(k_pol, state))
    s = epochs * steps
    return jax.block_until_ready(state), s


def main() -> None:
    ap = _common.parser("profile_swarm", __doc__, repeats=9)
    ap.add_argument("--warm-epochs", type=int, default=10, help="epochs run to make the state")
    ap.add_argument("--trial-repeats", type=int, default=3, help="timed whole trials")
    ap.add_argument("--scenario", default="swarm")
    args = ap.parse_args()
    if args.quick:
        args.warm_epochs, args.repeats, args.trial_repeats = 1, 2, 1
    options = _common.compiler_options(args.quick) or trial_compiler_options("base")
    seed = 0
    sc = load_scenario(args.scenario)
    tr, cs = sc.tracker, sc.consensus
    n = len(sc.agents)
    truth = trial_truth(sc, seed, 0)
    circles = forest_circles(forest_key(trial_key(seed, 0)), sc.map)
    params = fleet_params(sc, map_circles=circles)
    decide = make_policy("base", sc)
    t0 = time.perf_counter()
    state, s = _warm_state(sc, truth, params, decide, args.warm_epochs, seed)
    warm_s = time.perf_counter() - t0
    n_conf = int(jnp.sum(state.tables.status == 2))
    n_occ = int(jnp.sum(state.tables.status != 0))
    print(
        f"state after {args.warm_epochs} epochs ({warm_s:.1f} s): {n_occ} occupied slots, "
        f"{n_conf} confirmed, over {n} agents"
    )

    key = jax.random.PRNGKey(1)
    tp, te = truth.pos[s + 1], truth.exists[s + 1]
    agents = jax.vmap(agent_step, in_axes=(0, 0, 0, None))(
        state.agents, state.control, params.v_max, sc.sim.dt
    )
    visible = te & ~occluded_batch(params.occ, tp)
    meas = partial(
        measure,
        p_d=sc.sim.p_d,
        max_meas=tr.max_meas,
        noise_scale=sc.sim.noise_scale,
        clutter_rate=sc.sim.clutter_rate,
        pack=tr.meas_overflow == "drop",
    )
    scans = jax.vmap(meas, in_axes=(0, 0, None, None, 0))(
        jax.random.split(key, n), agents.pos, tp, visible, params.cams
    )[0]
    F, Q = params.F, params.Q
    H = jnp.asarray(H_POS, jnp.float32)
    tables = state.tables
    ids = jnp.arange(n)

    # --- pieces of one tracker step, vmapped over the agents (as tracker_step does) ---
    def t_predict(tab):
        inner = jax.vmap(predict, in_axes=(0, 0, None, None))
        return jax.vmap(inner, in_axes=(0, 0, None, None))(tab.mean, tab.cov, F, Q)

    mean_p, cov_p = jax.jit(t_predict)(tables)

    def t_innov(mean, cov, pos):
        def one(m, c, p, cam):
            R = noise_cov_batch(p, m[:, :2], cam)
            return jax.vmap(innovation, in_axes=(0, 0, None, 0))(m, c, H, R), R

        return jax.vmap(one)(mean, cov, pos, params.cams)

    (z_pred, S), R = jax.jit(t_innov)(mean_p, cov_p, agents.pos)
    occupied = tables.status != 0
    thr = jpda.gate_threshold(tr.p_g)

    def t_gate(z_pred, S, occupied, scans):
        return jax.vmap(jpda.gate, in_axes=(0, 0, 0, 0, 0, None))(
            z_pred, S, scans.z, occupied, scans.valid, thr
        )

    gated, log_lik = jax.jit(t_gate)(z_pred, S, occupied, scans)

    def t_assoc(log_lik, gated, occupied, rows=LBP_ROWS):
        return jax.vmap(
            partial(
                jpda.association_probabilities,
                p_d=tr.p_d,
                p_g=tr.p_g,
                clutter_density=tr.clutter_density,
                method=tr.association,
                lbp_iterations=tr.lbp_iterations,
                lbp_rows=rows,
            )
        )(log_lik, gated, occupied)

    beta = jax.jit(t_assoc)(log_lik, gated, occupied)

    def t_update(mean, cov, z, beta, R):
        return jax.vmap(
            jax.vmap(jpda.jpda_update, in_axes=(0, 0, None, 0, 0, None)),
            in_axes=(0, 0, 0, 0, 0, None),
        )(mean, cov, z, beta, R, H)

    def t_manage(tab, counted, detected):
        def one(t, c, d):
            return confirm_and_delete(record_scan(t, c, d), tr)

        return jax.vmap(one)(tab, counted, detected)

    def t_birth(tab, labels, scans, pos, unclaimed):
        def one(t, lab, sc_, p, cam, u, i):
            Rm = noise_cov_batch(p, sc_.z, cam)
            return birth(t, lab, sc_.z, Rm, u, agent_id=i, n_agents=n, cfg=tr)

        return jax.vmap(one)(tab, labels, scans, pos, params.cams, unclaimed, ids)

    counted = occupied
    detected = occupied & (beta[..., 0] < 0.5)
    unclaimed = scans.valid & ~jnp.any(gated, axis=1)

    def t_tracker(tab, labels, scans, pos):
        return jax.vmap(
            partial(tracker_step, n_agents=n, cfg=tr), in_axes=(0, 0, 0, 0, 0, None, None, None)
        )(tab, labels, scans, pos, params.cams, params.occ, F, Q, agent_id=ids)

    def t_measure(k, pos, tp, visible):
        return jax.vmap(meas, in_axes=(0, 0, None, None, 0))(
            jax.random.split(k, n), pos, tp, visible, params.cams
        )

    def t_move(st, tp, te):
        a = jax.vmap(agent_step, in_axes=(0, 0, 0, None))(
            st.agents, st.control, params.v_max, sc.sim.dt
        )
        return a, te & ~occluded_batch(params.occ, tp)

    def t_graph(pos):
        adj = proximity_graph(pos, cs.comm_range)
        return cap_degree(adj, cs.max_neighbours, pos) if cs.max_neighbours else adj

    adj = jax.jit(t_graph)(agents.pos)

    def t_consensus(tab, adj, slots=None):
        return consensus(
            tab,
            adj,
            iterations=cs.iterations,
            weights=cs.weights,
            gate=jpda.gate_threshold(cs.gate_prob, dim=2),
            tentative_blocks_adoption=True,
            max_neighbours=cs.max_neighbours,
            slots=slots,
        )

    def t_active(tab, adj):
        return on_active_slots(lambda t, slots: t_consensus(t, adj, slots), tab)

    def t_otf(k, tab, labels, pos, tp, visible):
        return observe_track_fuse(k, tab, labels, pos, tp, visible, params, sc, F, Q)

    def t_step(k, st, tp, te):
        return sensing_step(k, st, tp, te, params, sc)

    def t_ospa(tab, tp, te):
        return fleet_ospa(tab, tp, te, c=40.0, p=2.0)

    def t_policy(k, st):
        return decide(k, st, params)

    def t_truth(k):
        tc = sc.truth
        return generate_truth(
            truth_key(k, tc.truth_seed, tc.per_trial), tc, sc.map, sc.sim.n_steps, sc.sim.dt
        )

    def t_forest(k):
        return forest_circles(forest_key(k), sc.map)

    tk = trial_key(seed, 0)
    pieces = {  # name: (function, args, calls per trial)
        "move+occlusion": (t_move, (state, tp, te), 200),
        "measure": (t_measure, (key, agents.pos, tp, visible), 200),
        "tracker_step (all)": (t_tracker, (tables, state.next_label, scans, agents.pos), 200),
        "  predict": (t_predict, (tables,), 200),
        "  R+innovation": (t_innov, (mean_p, cov_p, agents.pos), 200),
        "  gate": (t_gate, (z_pred, S, occupied, scans), 200),
        "  association (LBP, active rows)": (t_assoc, (log_lik, gated, occupied), 200),
        "  association (LBP, all rows)": (
            partial(t_assoc, rows=0),
            (log_lik, gated, occupied),
            200,
        ),
        "  jpda_update": (t_update, (mean_p, cov_p, scans.z, beta, R), 200),
        "  management": (t_manage, (tables, counted, detected), 200),
        "  birth": (t_birth, (tables, state.next_label, scans, agents.pos, unclaimed), 200),
        "graph+cap": (t_graph, (agents.pos,), 200),
        "consensus (all slots)": (t_consensus, (tables, adj), 200),
        "consensus (active slots)": (t_active, (tables, adj), 200),
        "observe_track_fuse": (
            t_otf,
            (key, tables, state.next_label, agents.pos, tp, visible),
            200,
        ),
        "sensing_step": (t_step, (key, state, tp, te), 200),
        "fleet OSPA": (t_ospa, (tables, tp, te), 40),
        "policy (base)": (t_policy, (key, state), 40),
        "truth": (t_truth, (tk,), 1),
        "forest": (t_forest, (tk,), 1),
    }
    compiled, compile_s = {}, {}
    for name, (fn, a, _) in pieces.items():
        compiled[name], compile_s[name] = _common.compile_jitted(fn, *a, options=options)
    calls = {name: (lambda c=compiled[name], a=pieces[name][1]: c(*a)) for name in pieces}
    times = _common.time_interleaved(calls, args.repeats)

    # --- the whole trial: the program `jaxmtt run` compiles ---
    shape, numbers = scenario_numbers(sc)
    prog = trial_program(shape, "base")
    t0 = time.perf_counter()
    trial = prog.lower(tk, truth, numbers).compile()
    trial_compile = time.perf_counter() - t0
    trial_times = _common.time_calls(
        lambda: trial(tk, truth, numbers), args.trial_repeats, warmup=0
    )

    rows, out = [], {}
    for name, (_, _, per) in pieces.items():
        med = float(np.median(times[name]))
        out[name.strip()] = {
            "median_ms": 1e3 * med,
            "p10_ms": 1e3 * float(np.percentile(times[name], 10)),
            "p90_ms": 1e3 * float(np.percentile(times[name], 90)),
            "calls_per_trial": per,
            "per_trial_s": med * per,
            "compile_s": compile_s[name],
        }
        rows.append(
            [name, f"{1e3 * med:.2f}", str(per), f"{med * per:.2f}", f"{compile_s[name]:.1f}"]
        )
    tmed = float(np.median(trial_times))
    rows.append(["whole trial", f"{1e3 * tmed:.0f}", "1", f"{tmed:.2f}", f"{trial_compile:.1f}"])
    _common.print_table(["piece", "median ms", "calls/trial", "s/trial", "compile s"], rows)
    doc = _common.metadata(
        "profile_swarm",
        args.quick,
        {
            "scenario": args.scenario,
            "warm_epochs": args.warm_epochs,
            "repeats": args.repeats,
            "trial_repeats": args.trial_repeats,
            "compiler_options": options,
            "occupied_slots": n_occ,
            "confirmed_slots": n_conf,
        },
    )
    doc["pieces"] = out
    doc["trial"] = {"median_s": tmed, "all_s": trial_times.tolist(), "compile_s": trial_compile}
    _common.write_json(doc, args.out)


if __name__ == "__main__":
    main()
