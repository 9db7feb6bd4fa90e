"""The levers of large fleets (jaxmtt issue 16): a degree cap on the communication graph with a
consensus that visits only the kept neighbours, and scans packed into fewer measurement slots.

Each lever is checked against what it replaces: the capped consensus against the uncapped one on
the capped graph, bit for bit; ``cap_degree`` against a brute-force numpy rule; a packed scan
against the slot-per-target scan.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_comms import assert_tables_equal
from test_consensus import make_fleet, random_spd  # the same fleet builders, T = 4, W = 5

from jaxmtt.config import ConfigError, ScenarioError
from jaxmtt.config.builtin_scenarios import builtin
from jaxmtt.config.toml_io import scenario_from_dict
from jaxmtt.consensus import cap_degree, consensus
from jaxmtt.sensors.camera import CameraParams, measure
from jaxmtt.types import CONFIRMED

GATE = 9.21

_consensus_jit = jax.jit(
    consensus,
    static_argnames=("iterations", "weights", "max_neighbours", "tentative_blocks_adoption"),
)


def run(fleet, adj, **kw):
    with jax.disable_jit(False):
        return _consensus_jit(fleet, adj, iterations=3, weights="metropolis", gate=GATE, **kw)


def six_agents(rng):
    """Six agents: targets 0 and 1 held by all (own labels), target 2 only by agents 4 and 5 (so
    it is adopted along the links), noisy copies."""
    truth = np.array([[0.0, 0.0, 1.0, 0.5], [40.0, 10.0, -1.0, 0.0], [-30.0, 20.0, 0.0, 1.0]])
    tracks = {}
    for i in range(6):
        held = (0, 1, 2) if i >= 4 else (0, 1)
        tracks[i] = [
            (k, truth[k] + rng.normal(scale=0.3, size=4), random_spd(rng), CONFIRMED, 10 * i + k)
            for k in held
        ]
    return make_fleet(6, tracks)


def numpy_cap(adj, d, pos=None):
    """Brute force: each agent keeps its d nearest neighbours (ties: lower index), or its d
    lowest-index neighbours without ``pos``; a link stays when both ends keep it."""
    n = len(adj)
    keep = np.zeros_like(adj)
    for i in range(n):
        nbrs = [j for j in range(n) if j != i and adj[i, j]]
        nbrs.sort(key=lambda j: (0.0 if pos is None else float(((pos[i] - pos[j]) ** 2).sum()), j))
        keep[i, nbrs[:d]] = True
    return keep & keep.T


@pytest.mark.parametrize("d", [1, 2, 3, 5])
def test_cap_degree_matches_brute_force(d):
    rng = np.random.default_rng(d)
    pos = rng.uniform(0, 50, (9, 2)).astype(np.float32)
    adj = np.asarray(jnp.sum((pos[:, None] - pos[None]) ** 2, -1) <= 30.0**2) & ~np.eye(
        9, dtype=bool
    )
    assert adj.sum(1).max() > d  # the cap binds somewhere
    got = np.asarray(cap_degree(adj, d, pos))
    np.testing.assert_array_equal(got, numpy_cap(adj, d, pos))
    assert np.array_equal(got, got.T) and not np.any(got & ~adj) and got.sum(1).max() <= d
    # by index when no positions are given, and no change where no degree exceeds the cap
    np.testing.assert_array_equal(np.asarray(cap_degree(adj, d)), numpy_cap(adj, d))
    ring = np.roll(np.eye(9, dtype=bool), 1, 1) | np.roll(np.eye(9, dtype=bool), -1, 1)
    np.testing.assert_array_equal(np.asarray(cap_degree(ring, max(d, 2), pos)), ring)
    with pytest.raises(ValueError, match="max_degree must be an int >= 1"):
        cap_degree(adj, 0)


def test_capped_consensus_is_the_uncapped_one_on_the_capped_graph():
    fleet = six_agents(np.random.default_rng(0))
    full = ~np.eye(6, dtype=bool)
    for d in (1, 2, 3):
        got = run(fleet, full, max_neighbours=d)
        want = run(fleet, np.asarray(cap_degree(full, d)))
        assert_tables_equal(got, want)
    # where no degree exceeds the cap, the cap changes nothing (a ring: degree 2, cap 3)
    ring = np.roll(np.eye(6, dtype=bool), 1, 1) | np.roll(np.eye(6, dtype=bool), -1, 1)
    got = run(fleet, ring, max_neighbours=3)
    assert_tables_equal(got, run(fleet, ring))
    # it did fuse, and target 2 was adopted beyond its two holders
    assert not np.array_equal(np.asarray(got.mean), np.asarray(fleet.mean))
    holds_2 = np.any(np.abs(np.asarray(got.mean)[..., 0] + 30.0) < 2.0, axis=1)
    assert holds_2.sum() > 2
    with pytest.raises(ValueError, match=r"consensus\.max_neighbours"):
        consensus(fleet, full, iterations=1, gate=GATE, max_neighbours=-1)


def _measure(key, max_meas, pack, p_d):
    cam = CameraParams(fov=jnp.float32(40.0), alpha=jnp.float32(0.1), r0=jnp.float32(2.0))
    targets = jnp.asarray(np.random.default_rng(3).uniform(-15, 15, (10, 2)), jnp.float32)
    scan, from_target, source = measure(
        key,
        jnp.zeros(2, jnp.float32),
        targets,
        jnp.ones(10, bool),
        cam,
        p_d=p_d,
        max_meas=max_meas,
        pack=pack,
    )
    return scan.z, scan.valid, source


def _scan(max_meas, pack, p_d=1.0, key=5):
    return tuple(np.asarray(a) for a in _measure(jax.random.PRNGKey(key), max_meas, pack, p_d))


def _packed_sources(keys):
    """``_scan(4, pack=True, key=k)``'s sources for every ``k`` of ``keys``, stacked: one
    compiled, vmapped program of the same draws (200 eager calls cost 5 times as much)."""
    fn = jax.jit(jax.vmap(lambda k: _measure(jax.random.PRNGKey(k), 4, True, 1.0)[2]))
    with jax.disable_jit(False):
        return np.asarray(fn(jnp.asarray(keys)))


def test_a_packed_scan_keeps_a_random_subset_and_equals_the_full_scan_when_they_fit():
    z, valid, src = _scan(12, pack=False)
    zp, validp, srcp = _scan(12, pack=True)  # 10 detections fit in 12 slots: the same scan
    np.testing.assert_array_equal(zp, z)
    np.testing.assert_array_equal(validp, valid)
    np.testing.assert_array_equal(srcp, src)
    z4, valid4, src4 = _scan(4, pack=True)  # 10 detections, 4 slots: 4 of them, as measured
    assert valid4.all() and len(set(src4.tolist())) == 4
    for slot, k in enumerate(src4):
        np.testing.assert_array_equal(z4[slot], z[src == k][0])
    # which 4 survive is random, not the lowest target indices: over 200 scans every target
    # is kept about 4/10 of the time (binomial, 3.5 sigma band)
    kept = np.zeros(10)
    for src_k in _packed_sources(np.arange(200)):
        kept[src_k] += 1
    assert np.all(np.abs(kept / 200 - 0.4) < 3.5 * np.sqrt(0.4 * 0.6 / 200)), kept
    # with misses the packed scan holds the same detections as the slot-per-target scan
    _, v, s = _scan(12, pack=False, p_d=0.6)
    _, vp, sp = _scan(12, pack=True, p_d=0.6)
    assert 0 < v.sum() < 10 and sorted(sp[vp].tolist()) == sorted(s[v].tolist())


def _load(tracker=None, consensus=None):
    d = builtin("parking").to_dict()
    d["tracker"].update(tracker or {})
    d["consensus"].update(consensus or {})
    return scenario_from_dict(d)


def test_config_of_the_levers():
    park = builtin("parking")
    same = _load({"meas_overflow": "error"}, {"max_neighbours": 0})
    assert same.config_hash() == park.config_hash()
    assert _load(consensus={"max_neighbours": 2}).config_hash() != park.config_hash()
    with pytest.raises((ConfigError, ScenarioError), match='or set tracker.meas_overflow = "drop"'):
        _load({"max_meas": 3})
    assert _load({"max_meas": 3, "meas_overflow": "drop"}).tracker.max_meas == 3
    with pytest.raises((ConfigError, ScenarioError), match="tracker.meas_overflow"):
        _load({"meas_overflow": "truncate"})
    with pytest.raises(
        (ConfigError, ScenarioError), match=r"consensus.max_neighbours.*\[0, 1024\]"
    ):
        _load(consensus={"max_neighbours": 5000})


def test_local_fleet_is_the_nearest_agents_and_its_q_is_that_of_the_sub_fleet():
    import dataclasses

    from jaxmtt.fleet import fleet_params
    from jaxmtt.planning.belief import Belief, PlanInputs
    from jaxmtt.planning.policies import local_fleet, local_inputs
    from jaxmtt.planning.qvalue import draw_samples, q_values_from_samples

    pos = jnp.asarray([[0.0, 0.0], [10.0, 0.0], [3.0, 4.0], [-5.0, 0.0], [0.0, 50.0]])
    np.testing.assert_array_equal(np.asarray(local_fleet(pos, 0, 3)), [0, 2, 3])  # 5, 5: by index
    np.testing.assert_array_equal(np.asarray(local_fleet(pos, 4, 2)), [4, 2])
    # the Q of agent 1 with the local fleet (1, 2) equals the Q of a 2-agent scenario of them
    park = builtin("parking")
    sc = dataclasses.replace(park, planner=dataclasses.replace(park.planner, samples=4, horizon=2))
    pos3 = jnp.asarray([a.start for a in sc.agents], jnp.float32)
    rng = np.random.default_rng(0)
    mean = np.concatenate([rng.uniform(0, 50, (6, 2)), rng.normal(0, 1, (6, 2))], 1)
    belief = Belief(
        jnp.asarray(mean, jnp.float32),
        jnp.asarray(np.tile(np.diag([2.0, 2.0, 1.0, 1.0]), (6, 1, 1)), jnp.float32),
        jnp.asarray([True] * 5 + [False]),
    )
    trajs, _ = draw_samples(jax.random.PRNGKey(1), belief, sc)
    U = jnp.asarray(rng.uniform(-3, 3, (5, 3, 2)), jnp.float32)
    idx = jnp.asarray([1, 2])
    local = local_inputs(PlanInputs(belief, pos3, fleet_params(sc)), idx)
    sub = dataclasses.replace(sc, agents=tuple(sc.agents[k] for k in (1, 2)))
    want = PlanInputs(belief, pos3[idx], fleet_params(sub))
    q = jax.jit(q_values_from_samples, static_argnames=("scenario",))
    with jax.disable_jit(False):
        got, ref = q(trajs, None, local, U[:, idx], sc), q(trajs, None, want, U[:, idx], sub)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(ref))


@pytest.mark.jitted
def test_swarm_closed_loop_two_epochs():
    """The 24-UAV, 64-target swarm with its levers (LBP, packed scans, a degree cap on the
    consensus graph, a local fleet of 4 in the planner) through two epochs of agent-by-agent,
    compiled, with a tiny planner: the arrays have the trial's shapes and are finite, the
    planned velocities respect ``v_max``, every confirmed track sits on a target, and the
    consensus carries tracks to UAVs that never had a target in view."""
    import dataclasses

    from jaxmtt.planning.policies import make_policy
    from jaxmtt.sim.closed_loop import simulate, trial_key

    sc = builtin("swarm")
    assert sc.tracker.association == "lbp" and sc.tracker.meas_overflow == "drop"
    assert sc.consensus.max_neighbours > 0 and sc.planner.local_agents > 0
    sc = dataclasses.replace(
        sc,
        sim=dataclasses.replace(sc.sim, epochs=2),
        planner=dataclasses.replace(sc.planner, samples=2, population=4, generations=1, horizon=2),
    )
    n, K, T, steps = len(sc.agents), sc.truth.n_targets, sc.tracker.max_tracks, 5
    assert (n, K, T, sc.sim.steps_per_epoch) == (24, 64, 96, steps)
    with jax.disable_jit(False):
        fn = jax.jit(lambda k: simulate(k, sc, make_policy("agent-by-agent", sc)))
        res = jax.block_until_ready(fn(trial_key(0, 0)))
    assert res.agent_pos.shape == (2 * steps + 1, n, 2) and res.control.shape == (2, n, 2)
    assert res.tables.mean.shape == (2, n, T, 4) and res.ospa.shape == (2, n)
    for leaf in (res.agent_pos, res.control, res.ospa, res.tables.mean):
        assert np.all(np.isfinite(np.asarray(leaf)))
    # epoch 0 hovers; epoch 1 flies the planned velocities, within v_max
    speed = np.linalg.norm(np.asarray(res.control), axis=-1)
    v_max = np.array([a.v_max for a in sc.agents])
    assert np.all(speed[0] == 0) and np.all(speed[1] <= v_max + 1e-4) and np.any(speed[1] > 0.5)
    # every confirmed track within 8 m of a target (measured: at most 4.2 m; no clutter, so a
    # track farther off comes from a broken association, packing or fusion)
    conf = np.asarray(res.tables.status) == CONFIRMED
    for e in range(2):
        targets = np.asarray(res.truth.pos[(e + 1) * steps])[
            np.asarray(res.truth.exists[(e + 1) * steps])
        ]
        tracks = np.asarray(res.tables.mean[e])[conf[e]][:, :2]
        assert len(tracks) > 0
        assert np.linalg.norm(tracks[:, None] - targets[None], axis=-1).min(axis=1).max() < 8.0
    # UAVs with no target in their square view (side fov) at any scan of epoch 0 (they hover)
    fov = sc.agents[0].sensor.fov
    d = np.asarray(res.agent_pos[1 : steps + 1, :, None]) - np.asarray(
        res.truth.pos[1 : steps + 1, None]
    )
    blind = np.all(np.abs(d).max(axis=-1) > fov / 2, axis=(0, 2))
    assert blind.sum() >= 6  # most of the fleet: the check below is not vacuous
    assert np.all(np.asarray(res.n_confirmed)[0][blind] >= 1)
