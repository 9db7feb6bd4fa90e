r"""One decision of the crossing scenario under both fidelities: the Q-value over a velocity.

The decision state: the fleet after ``--epochs`` base-policy epochs of trial 0 of
``docs/results/scenarios/crossing.toml`` (targets 1 and 2 a few metres apart, about to cross in
agent 2's view). On agent 2's planning belief and one set of samples (the same for both), the
Q-value of agent 2 flying each velocity of a grid over its speed disc (the others flying their
base actions) is computed with the information and with the tracker fidelity
(``planner.fidelity``), and drawn side by side with each fidelity's best velocity marked.

    python docs/results/fidelity_figure.py --out docs/figures/fidelity_q_crossing.png
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from jaxmtt.config.toml_io import load_scenario  # noqa: E402
from jaxmtt.fleet import FleetState, fleet_params  # noqa: E402
from jaxmtt.planning.policies import _base_actions, make_policy, plan_inputs  # noqa: E402
from jaxmtt.planning.qvalue import draw_samples, q_values_from_samples  # noqa: E402
from jaxmtt.sim.closed_loop import simulate, trial_key  # noqa: E402
from jaxmtt.types import AgentState  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def decision_state(sc, epochs: int):
    """The fleet after ``epochs`` base-policy epochs of trial 0, and the truth then."""
    sc_e = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, epochs=epochs))
    res = jax.jit(lambda k: simulate(k, sc_e, make_policy("base", sc_e)))(trial_key(0, 0))
    tables = jax.tree.map(lambda a: a[-1], res.tables)
    agents = AgentState(res.agent_pos[-1], res.agent_theta[-1], jnp.asarray(res.control[-1]))
    n = len(sc.agents)
    state = FleetState(agents, tables, jnp.zeros(n, jnp.int32), jnp.asarray(res.control[-1]))
    return state, np.asarray(res.truth.pos[-1])


def main(argv=None) -> int:
    """Draw the figure and print both fidelities' best velocities."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs/figures/fidelity_q_crossing.png")
    ap.add_argument("--epochs", type=int, default=9, help="base-policy epochs before the decision")
    ap.add_argument("--agent", type=int, default=1, help="the deciding agent (0-based)")
    ap.add_argument("--grid", type=int, default=41, help="velocities per axis")
    args = ap.parse_args(argv)
    sc = load_scenario(ROOT / "docs/results/scenarios/crossing.toml")
    state, truth = decision_state(sc, args.epochs)
    params = fleet_params(sc)
    inputs = plan_inputs(state, params, sc, args.agent)
    base_u = _base_actions(sc, state, params)
    v_max = float(sc.agents[args.agent].v_max)
    g = np.linspace(-v_max, v_max, args.grid)
    vx, vy = np.meshgrid(g, g)
    inside = vx**2 + vy**2 <= v_max**2 + 1e-9
    cand = np.stack([vx[inside], vy[inside]], axis=1)
    U = jnp.broadcast_to(base_u, (len(cand), *base_u.shape)).at[:, args.agent].set(cand)
    q = {}
    for fid in ("information", "tracker"):
        s = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, fidelity=fid))
        trajs, keys = draw_samples(jax.random.PRNGKey(3), inputs.belief, s)
        f = jax.jit(lambda u, s=s, t=trajs, k=keys: q_values_from_samples(t, k, inputs, u, s))
        q[fid] = np.asarray(f(U))
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), constrained_layout=True)
    for ax, (fid, vals) in zip(axes, q.items(), strict=True):
        img = np.full(vx.shape, np.nan)
        img[inside] = vals
        m = ax.imshow(img, origin="lower", extent=(-v_max, v_max, -v_max, v_max), cmap="viridis")
        best = cand[int(np.argmax(vals))]
        ax.plot(*best, "w*", ms=14, mec="k", label=f"best ({best[0]:.1f}, {best[1]:.1f}) m/s")
        ax.plot(*np.asarray(base_u[args.agent]), "rx", ms=10, mew=2, label="base policy")
        ax.set_title(f"{fid} fidelity: Q of agent {args.agent + 1}'s velocity")
        ax.set_xlabel("v_x (m/s)")
        ax.set_ylabel("v_y (m/s)")
        ax.legend(loc="lower left", fontsize=8)
        fig.colorbar(m, ax=ax, shrink=0.85, label="Q (minus summed position-covariance trace)")
    sep = np.linalg.norm(truth[0] - truth[1])
    fig.suptitle(
        f"crossing, trial 0, t = {args.epochs} s: targets 1 and 2 are {sep:.1f} m apart in agent "
        f"{args.agent + 1}'s view; same belief, same samples"
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    for fid, vals in q.items():
        best = cand[int(np.argmax(vals))]
        print(f"{fid}: Q in [{vals.min():.1f}, {vals.max():.1f}], best velocity {best}")
    print(f"targets 1-2 apart: {sep:.2f} m; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
