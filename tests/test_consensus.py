"""Tests of jaxmtt.consensus: graph, weights, track-to-track association, consensus of information.

Shapes are kept the same across the eager tests (n = 3 agents, T = 4 slots, W = 5) so that the
eagerly executed primitives are compiled once per session. ``consensus`` itself is compiled at
the call site (:func:`run_consensus`); tests that need many iterations run compiled
(``@pytest.mark.jitted``); the eager/compiled equivalence is checked separately.
"""

from __future__ import annotations

import inspect
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from jaxmtt.consensus import (
    associate_tracks,
    consensus,
    consensus_weights,
    degrees,
    proximity_graph,
)
from jaxmtt.fleet import on_active_slots, slot_tiers
from jaxmtt.types import CONFIRMED, EMPTY, TENTATIVE, TrackTable

T_CAP = 4
WINDOW = 5
GATE = 9.21  # chi-square 99 %, 2 dof

_STATIC = ("iterations", "weights", "share", "tentative_blocks_adoption")
_consensus_jit = jax.jit(consensus, static_argnames=_STATIC)
#: the library's defaults of the static arguments, filled in by :func:`run_consensus`: ``jit``
#: keys its cache on the keywords as passed, so ``weights`` omitted and ``weights="paper"`` would
#: be two compilations of one program
_STATIC_DEFAULTS = {
    k: p.default
    for k, p in inspect.signature(consensus).parameters.items()
    if k in _STATIC and p.default is not inspect.Parameter.empty
}


def run_consensus(fleet, adj, **kwargs):
    """``consensus`` compiled at the call site, also inside the eager tests: the library has
    no eager-mode path of its own, and an eagerly executed *batched* ``lax.while_loop`` (the
    auction, vmapped over agents) is recompiled at every call (~15 s a test). The static
    arguments left out take the library's defaults explicitly, so that equal settings share
    one compiled program across the tests (all n = 3 agents, T = 4 slots)."""
    with jax.disable_jit(False):
        return _consensus_jit(fleet, adj, **{**_STATIC_DEFAULTS, **kwargs})


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def random_spd(rng, scale=1.0):
    a = rng.normal(size=(4, 4))
    return scale * (a @ a.T / 4.0 + 0.5 * np.eye(4))


def make_fleet(n, tracks, dtype=np.float32):
    """tracks: {agent: [(slot, mean, cov, status, label), ...]} -> stacked TrackTable."""
    mean = np.zeros((n, T_CAP, 4))
    cov = np.tile(np.eye(4), (n, T_CAP, 1, 1))
    status = np.full((n, T_CAP), EMPTY, np.int32)
    label = np.full((n, T_CAP), -1, np.int32)
    history = np.zeros((n, T_CAP, WINDOW), bool)
    n_counted = np.zeros((n, T_CAP), np.int32)
    for i, rows in tracks.items():
        for slot, m, c, s, lab in rows:
            mean[i, slot] = m
            cov[i, slot] = c
            status[i, slot] = s
            label[i, slot] = lab
            history[i, slot] = [True, False, True, True, False]
            n_counted[i, slot] = 4
    return TrackTable(
        mean=jnp.asarray(mean, dtype),
        cov=jnp.asarray(cov, dtype),
        status=jnp.asarray(status),
        history=jnp.asarray(history),
        n_counted=jnp.asarray(n_counted),
        label=jnp.asarray(label),
    )


def np_adj(edges, n):
    a = np.zeros((n, n), bool)
    for i, j in edges:
        a[i, j] = a[j, i] = True
    return a


def same_targets_fleet(n, rng, dtype=np.float32, slots=None):
    """Every agent holds the same 2 well-separated targets (noisy means, random covariances)."""
    truth = np.array([[0.0, 0.0, 1.0, 0.5], [40.0, 10.0, -1.0, 0.0]])
    tracks = {}
    for i in range(n):
        order = slots[i] if slots is not None else (0, 1)
        tracks[i] = [
            (
                order[k],
                truth[k] + rng.normal(scale=0.3, size=4),
                random_spd(rng),
                CONFIRMED,
                10 * i + k,
            )
            for k in range(2)
        ]
    return make_fleet(n, tracks, dtype), tracks


def information(tracks, n):
    """[n, 2, 4, 4], [n, 2, 4] information pairs of the 'same_targets_fleet' targets by target."""
    om = np.zeros((n, 2, 4, 4))
    q = np.zeros((n, 2, 4))
    for i in range(n):
        for k, (_, m, c, _, _) in enumerate(tracks[i]):
            om[i, k] = np.linalg.inv(c)
            q[i, k] = om[i, k] @ m
    return om, q


def fused_information(table, tracks, n):
    """Information pairs of the fused tables, per target (slot as in `tracks`)."""
    om = np.zeros((n, 2, 4, 4))
    q = np.zeros((n, 2, 4))
    for i in range(n):
        for k, (slot, *_rest) in enumerate(tracks[i]):
            c = np.asarray(table.cov[i, slot], np.float64)
            om[i, k] = np.linalg.inv(c)
            q[i, k] = om[i, k] @ np.asarray(table.mean[i, slot], np.float64)
    return om, q


def assert_table_slot_equal(a, b, i, slot):
    for name in TrackTable._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(a, name)[i, slot]), np.asarray(getattr(b, name)[i, slot]), name
        )


# --------------------------------------------------------------------------------------------
# graph and weights
# --------------------------------------------------------------------------------------------


def test_proximity_graph_and_degrees_match_brute_force():
    rng = np.random.default_rng(0)
    for trial in range(5):
        n = 7
        pos = rng.uniform(0, 100, size=(n, 2))
        d_c = 35.0
        active = rng.uniform(size=n) < 0.8 if trial % 2 else None
        adj = np.asarray(proximity_graph(jnp.asarray(pos), d_c, active))
        ref = np.zeros((n, n), bool)
        for i in range(n):
            for j in range(n):
                ok = i != j and np.hypot(*(pos[i] - pos[j])) <= d_c
                if active is not None:
                    ok = ok and active[i] and active[j]
                ref[i, j] = ok
        np.testing.assert_array_equal(adj, ref)
        np.testing.assert_array_equal(adj, adj.T)
        assert not adj.diagonal().any()
        np.testing.assert_array_equal(np.asarray(degrees(jnp.asarray(adj))), ref.sum(axis=1))


def test_proximity_graph_boundary_and_validation():
    pos = jnp.asarray([[0.0, 0.0], [3.0, 4.0], [0.0, 5.0001]])
    adj = np.asarray(proximity_graph(pos, 5.0))
    assert adj[0, 1] and adj[1, 0]  # exactly at d_c: connected
    assert not adj[0, 2]
    with pytest.raises(ValueError, match="comm_range"):
        proximity_graph(pos, -1.0)
    with pytest.raises(ValueError, match="comm_range"):
        proximity_graph(pos, float("nan"))


def test_consensus_weights_properties():
    rng = np.random.default_rng(1)
    for _ in range(5):
        n = 6
        upper = np.triu(rng.uniform(size=(n, n)) < 0.4, 1)
        a = upper | upper.T
        d = a.sum(axis=1)
        wp = np.asarray(consensus_weights(jnp.asarray(a), "paper"), np.float64)
        ref = np.where(a | np.eye(n, dtype=bool), 1.0 / (1.0 + d)[:, None], 0.0)
        np.testing.assert_allclose(wp, ref, rtol=1e-6)
        np.testing.assert_allclose(wp.sum(axis=1), 1.0, rtol=1e-6)
        wm = np.asarray(consensus_weights(jnp.asarray(a), "metropolis"), np.float64)
        np.testing.assert_allclose(wm.sum(axis=1), 1.0, rtol=1e-6)
        np.testing.assert_allclose(wm.sum(axis=0), 1.0, rtol=1e-6)
        np.testing.assert_allclose(wm, wm.T, rtol=1e-6)
        assert (wm >= -1e-7).all()
        assert (wm[~(a | np.eye(n, dtype=bool))] == 0).all()
    with pytest.raises(ValueError, match="kind"):
        consensus_weights(jnp.asarray(a), "uniform")


# --------------------------------------------------------------------------------------------
# track-to-track association
# --------------------------------------------------------------------------------------------


def test_associate_tracks_permutation_gate_and_labels():
    eye = np.eye(4)
    mean_a = np.array([[0, 0, 0, 0], [10, 0, 0, 0], [20, 0, 0, 0], [99, 99, 0, 0]], float)
    # b holds a's first two targets in swapped slots, one far-away track and an empty slot.
    mean_b = np.array([[10.5, 0, 0, 0], [0.2, -0.3, 0, 0], [60, 0, 0, 0], [20, 0, 0, 0]], float)
    cov = np.tile(eye, (4, 1, 1))
    ok_a = np.array([True, True, True, False])
    ok_b = np.array([True, True, True, False])
    args = [jnp.asarray(x) for x in (mean_a, cov, ok_a, mean_b, cov, ok_b)]
    match = np.asarray(associate_tracks(*args, gate=GATE))
    np.testing.assert_array_equal(match, [1, 0, -1, -1])

    # Two close tracks: by distance a0<->b0, a1<->b1; equal labels (within the gate) override.
    mean_a = np.array([[0, 0, 0, 0], [1.0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]], float)
    mean_b = np.array([[0.1, 0, 0, 0], [1.1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]], float)
    ok = np.array([True, True, False, False])
    args = [jnp.asarray(x) for x in (mean_a, cov, ok, mean_b, cov, ok)]
    np.testing.assert_array_equal(np.asarray(associate_tracks(*args, gate=GATE))[:2], [0, 1])
    lab_a = jnp.asarray([5, 6, -1, -1])
    lab_b = jnp.asarray([6, 5, -1, -1])
    got = associate_tracks(*args, gate=GATE, label_a=lab_a, label_b=lab_b)
    np.testing.assert_array_equal(np.asarray(got)[:2], [1, 0])
    # ... but a label never overrides the gate.
    mean_b_far = mean_b.copy()
    mean_b_far[1, 0] = 50.0
    args = [jnp.asarray(x) for x in (mean_a, cov, ok, mean_b_far, cov, ok)]
    got = np.asarray(associate_tracks(*args, gate=GATE, label_a=lab_a, label_b=lab_b))
    assert got[0] != 1 and got[1] != 1
    with pytest.raises(ValueError, match="gate"):
        associate_tracks(*args, gate=0.0)


def test_associate_tracks_matches_scipy_on_random_gated_problems():
    rng = np.random.default_rng(2)
    for _ in range(4):
        mean_a = np.zeros((T_CAP, 4))
        mean_b = np.zeros((T_CAP, 4))
        mean_a[:, :2] = rng.uniform(0, 6, size=(T_CAP, 2))
        mean_b[:, :2] = rng.uniform(0, 6, size=(T_CAP, 2))
        cov_a = np.stack([random_spd(rng) for _ in range(T_CAP)])
        cov_b = np.stack([random_spd(rng) for _ in range(T_CAP)])
        ok_a = rng.uniform(size=T_CAP) < 0.8
        ok_b = rng.uniform(size=T_CAP) < 0.8
        args = [jnp.asarray(x) for x in (mean_a, cov_a, ok_a, mean_b, cov_b, ok_b)]
        match = np.asarray(associate_tracks(*args, gate=GATE))
        # Reference: maximise the number of gated pairs, then minimise their total d2.
        d2 = np.array(
            [
                [
                    (mean_a[a, :2] - mean_b[b, :2])
                    @ np.linalg.solve(
                        cov_a[a, :2, :2] + cov_b[b, :2, :2], mean_a[a, :2] - mean_b[b, :2]
                    )
                    for b in range(T_CAP)
                ]
                for a in range(T_CAP)
            ]
        )
        allowed = ok_a[:, None] & ok_b[None, :] & (d2 <= GATE)
        big = 1e3
        rows, cols = linear_sum_assignment(np.where(allowed, d2, big))
        ref_pairs = {(r, c) for r, c in zip(rows, cols, strict=True) if allowed[r, c]}
        got_pairs = {(a, int(b)) for a, b in enumerate(match) if b >= 0}
        assert len(got_pairs) == len(ref_pairs)
        assert all(allowed[a, b] for a, b in got_pairs)
        got_cost = sum(d2[a, b] for a, b in got_pairs)
        ref_cost = sum(d2[a, b] for a, b in ref_pairs)
        assert got_cost == pytest.approx(ref_cost, rel=1e-4, abs=1e-4)


# --------------------------------------------------------------------------------------------
# consensus: values
# --------------------------------------------------------------------------------------------


def test_one_paper_iteration_equals_numpy_reference():
    rng = np.random.default_rng(3)
    n = 3
    # Agent 2 stores the targets in swapped slots and other labels: association must find them.
    fleet, tracks = same_targets_fleet(n, rng, np.float32, slots=[(0, 1), (0, 1), (3, 0)])
    a = np_adj([(0, 1), (1, 2)], n)
    out = run_consensus(fleet, jnp.asarray(a), iterations=1, weights="paper", gate=50.0)
    om0, q0 = information(tracks, n)
    d = a.sum(axis=1)
    for i in range(n):
        group = [i] + list(np.flatnonzero(a[i]))
        for k, (slot, *_rest) in enumerate(tracks[i]):
            om = sum(om0[j, k] for j in group) / (1 + d[i])
            q = sum(q0[j, k] for j in group) / (1 + d[i])
            np.testing.assert_allclose(
                np.asarray(out.cov[i, slot]), np.linalg.inv(om), rtol=2e-4, atol=2e-5
            )
            np.testing.assert_allclose(
                np.asarray(out.mean[i, slot]), np.linalg.solve(om, q), rtol=2e-4, atol=2e-4
            )
            # A fused track keeps the agent's own label, status and history.
            for name in ("status", "history", "n_counted", "label"):
                np.testing.assert_array_equal(
                    np.asarray(getattr(out, name)[i, slot]),
                    np.asarray(getattr(fleet, name)[i, slot]),
                )
    np.testing.assert_array_equal(np.asarray(out.status), np.asarray(fleet.status))


def _spread(om, q):
    """Largest deviation of any agent's (Omega, q) from the agents' mean."""
    return max(
        np.abs(om - om.mean(axis=0, keepdims=True)).max(),
        np.abs(q - q.mean(axis=0, keepdims=True)).max(),
    )


@pytest.mark.jitted
def test_metropolis_converges_to_exact_network_average(x64):
    rng = np.random.default_rng(4)
    n = 4
    fleet, tracks = same_targets_fleet(n, rng, np.float64)
    a = jnp.asarray(np_adj([(0, 1), (1, 2), (2, 3)], n))  # a path: slowest mixing
    step = jax.jit(partial(consensus, iterations=1, weights="metropolis", gate=50.0))
    om0, q0 = information(tracks, n)
    spreads = [_spread(om0, q0)]
    table = fleet
    for _ in range(120):  # second eigenvalue of W is 0.805: 0.805^120 ~ 5e-12
        table = step(table, a)
        spreads.append(_spread(*fused_information(table, tracks, n)))
    spreads = np.array(spreads)
    assert (np.diff(spreads) <= 1e-9 * spreads[0]).all(), spreads  # non-increasing
    assert spreads[-1] < 1e-9 * spreads[0]
    om, q = fused_information(table, tracks, n)
    for i in range(n):
        np.testing.assert_allclose(om[i], om0.mean(axis=0), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(q[i], q0.mean(axis=0), rtol=1e-6, atol=1e-9)


@pytest.mark.jitted
def test_paper_weights_converge_to_degree_weighted_average(x64):
    rng = np.random.default_rng(5)
    n = 4
    fleet, tracks = same_targets_fleet(n, rng, np.float64)
    a_np = np_adj([(0, 1), (0, 2), (0, 3)], n)  # a star: degrees 3, 1, 1, 1
    out = jax.jit(partial(consensus, iterations=80, weights="paper", gate=50.0))(
        fleet, jnp.asarray(a_np)
    )
    om0, q0 = information(tracks, n)
    pi = 1.0 + a_np.sum(axis=1)
    pi = pi / pi.sum()
    om_lim = np.einsum("i,ikab->kab", pi, om0)
    q_lim = np.einsum("i,ika->ka", pi, q0)
    om, q = fused_information(out, tracks, n)
    for i in range(n):
        np.testing.assert_allclose(om[i], om_lim, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(q[i], q_lim, rtol=1e-6, atol=1e-9)
    # ... which differs from the plain average on this irregular graph.
    assert np.abs(q_lim - q0.mean(axis=0)).max() > 1e-3


@pytest.mark.jitted
@pytest.mark.parametrize("weights", ["paper", "metropolis"])
def test_L_iterations_equal_W_to_the_L_when_every_agent_holds_every_track(x64, weights):
    """The planner's model of consensus (the fused Q kernel applies ``W^L`` to the imagined
    information, docs/planning.md): when every agent holds every track, ``L`` iterations of
    :func:`consensus` are exactly ``X(L) = W^L X(0)`` for finite ``L``, not only in the limit."""
    rng = np.random.default_rng(11)
    n, L = 4, 5
    fleet, tracks = same_targets_fleet(n, rng, np.float64, slots=[(0, 1), (1, 0), (0, 1), (2, 3)])
    a_np = np_adj([(0, 1), (1, 2), (2, 3), (0, 2)], n)  # irregular: degrees 2, 2, 3, 1
    a = jnp.asarray(a_np)
    out = jax.jit(partial(consensus, iterations=L, weights=weights, gate=50.0))(fleet, a)
    W = np.asarray(consensus_weights(a, weights), np.float64)
    WL = np.linalg.matrix_power(W, L)
    om0, q0 = information(tracks, n)
    om, q = fused_information(out, tracks, n)
    np.testing.assert_allclose(om, np.einsum("ij,jkab->ikab", WL, om0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(q, np.einsum("ij,jka->ika", WL, q0), rtol=1e-9, atol=1e-12)
    assert _spread(om, q) > 1e-6  # L = 5 is far from the limit: the test is not about the limit


def test_float32_results_stay_finite_and_positive_definite():
    rng = np.random.default_rng(6)
    n = 3
    fleet, _ = same_targets_fleet(n, rng, np.float32)
    a = jnp.asarray(np_adj([(0, 1), (1, 2)], n))
    out = run_consensus(fleet, a, iterations=2, weights="metropolis", gate=50.0)
    assert out.mean.dtype == jnp.float32 and out.cov.dtype == jnp.float32
    assert np.isfinite(np.asarray(out.mean)).all() and np.isfinite(np.asarray(out.cov)).all()
    cov = np.asarray(out.cov, np.float64)
    np.testing.assert_array_equal(cov, np.swapaxes(cov, -1, -2))
    assert (np.linalg.eigvalsh(cov) > 0).all()


# --------------------------------------------------------------------------------------------
# consensus: sharing rules
# --------------------------------------------------------------------------------------------


def test_adoption_by_neighbour_keeps_label_with_fresh_history():
    rng = np.random.default_rng(7)
    c0 = random_spd(rng)
    m0 = np.array([5.0, 5.0, 1.0, 0.0])
    other = np.array([-30.0, 0.0, 0.0, 0.0])
    fleet = make_fleet(
        3,
        {
            0: [(1, m0, c0, CONFIRMED, 7)],
            1: [(0, other, np.eye(4), CONFIRMED, 3)],  # slot 0 taken: adopts into slot 1
        },
    )
    a = jnp.asarray(np_adj([(0, 1)], 3))
    out = run_consensus(fleet, a, iterations=1, gate=GATE)
    assert int(out.status[1, 1]) == CONFIRMED
    assert int(out.label[1, 1]) == 7
    assert int(out.n_counted[1, 1]) == 0 and not np.asarray(out.history[1, 1]).any()
    # A single holder: the adopted copy is exact.
    np.testing.assert_array_equal(np.asarray(out.mean[1, 1]), np.asarray(fleet.mean[0, 1]))
    np.testing.assert_array_equal(np.asarray(out.cov[1, 1]), np.asarray(fleet.cov[0, 1]))
    # Agent 0 adopted agent 1's track in turn (slot 0) and its own track is untouched.
    assert int(out.label[0, 0]) == 3
    assert_table_slot_equal(out, fleet, 0, 1)
    assert_table_slot_equal(out, fleet, 1, 0)
    assert int((np.asarray(out.status[1]) != EMPTY).sum()) == 2
    # The isolated agent 2 is untouched.
    for name in TrackTable._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(out, name)[2]), np.asarray(getattr(fleet, name)[2])
        )
    # Next iteration: the two copies match by label and fuse; still one copy each.
    out2 = run_consensus(fleet, a, iterations=2, gate=GATE)
    assert sorted(np.asarray(out2.label[1]).tolist()) == [-1, -1, 3, 7]
    assert sorted(np.asarray(out2.label[0]).tolist()) == [-1, -1, 3, 7]


def test_two_holders_give_one_adopted_copy_with_renormalised_average():
    rng = np.random.default_rng(8)
    m = np.array([5.0, 5.0, 1.0, 0.0])
    m1, m2 = m + [0.2, -0.1, 0, 0], m + [-0.1, 0.3, 0.1, 0]
    c1, c2 = random_spd(rng), random_spd(rng, 2.0)
    fleet = make_fleet(3, {1: [(2, m1, c1, CONFIRMED, 11)], 2: [(0, m2, c2, CONFIRMED, 22)]})
    a_np = np_adj([(0, 1), (0, 2)], 3)  # 1 and 2 only meet through 0
    for kind in ("paper", "metropolis"):
        out = run_consensus(fleet, jnp.asarray(a_np), iterations=1, weights=kind, gate=GATE)
        assert int((np.asarray(out.status[0]) != EMPTY).sum()) == 1
        assert int(out.status[0, 0]) == CONFIRMED
        assert int(out.label[0, 0]) == 11  # the lowest-index holder's label
        w = np.asarray(consensus_weights(jnp.asarray(a_np), kind))
        o1, o2 = np.linalg.inv(c1), np.linalg.inv(c2)
        om = (w[0, 1] * o1 + w[0, 2] * o2) / (w[0, 1] + w[0, 2])
        q = (w[0, 1] * o1 @ m1 + w[0, 2] * o2 @ m2) / (w[0, 1] + w[0, 2])
        np.testing.assert_allclose(
            np.asarray(out.cov[0, 0]), np.linalg.inv(om), rtol=2e-4, atol=2e-5
        )
        np.testing.assert_allclose(
            np.asarray(out.mean[0, 0]), np.linalg.solve(om, q), rtol=2e-4, atol=2e-4
        )


def test_chain_spreads_a_track_in_L_iterations():
    m0 = np.array([1.0, 2.0, 0.0, 0.0])
    fleet = make_fleet(3, {0: [(0, m0, np.eye(4), CONFIRMED, 42)]})
    a = jnp.asarray(np_adj([(0, 1), (1, 2)], 3))
    one = run_consensus(fleet, a, iterations=1, gate=GATE)
    assert 42 in np.asarray(one.label[1]).tolist()
    assert int((np.asarray(one.status[2]) != EMPTY).sum()) == 0
    two = run_consensus(fleet, a, iterations=2, gate=GATE)
    for i in range(3):
        labels = np.asarray(two.label[i]).tolist()
        assert labels.count(42) == 1
        slot = labels.index(42)
        assert int(two.status[i, slot]) == CONFIRMED
        np.testing.assert_allclose(np.asarray(two.mean[i, slot]), m0, atol=1e-5)
    assert int(two.n_counted[2, 0]) == 0


def test_tentative_tracks_stay_local_and_untouched():
    rng = np.random.default_rng(9)
    m = np.array([0.0, 0.0, 1.0, 1.0])
    fleet = make_fleet(
        3,
        {
            0: [(0, m + 0.1, random_spd(rng), TENTATIVE, 1)],
            1: [(0, m, random_spd(rng), CONFIRMED, 2)],
            2: [(3, m - 0.1, random_spd(rng), TENTATIVE, 3)],
        },
    )
    a = jnp.asarray(np_adj([(0, 1), (1, 2)], 3))
    out = run_consensus(fleet, a, iterations=1, gate=GATE)
    assert_table_slot_equal(out, fleet, 0, 0)
    assert_table_slot_equal(out, fleet, 2, 3)
    assert_table_slot_equal(out, fleet, 1, 0)  # nothing confirmed to fuse with
    assert 1 not in np.asarray(out.label[1]).tolist()  # tentative tracks are never sent
    # By default the neighbours still adopt agent 1's confirmed copy (a duplicate at 0 and 2) ...
    assert int(out.label[0, 1]) == 2 and int(out.label[2, 0]) == 2
    # ... unless a tentative track within the gate blocks the adoption.
    blocked = run_consensus(fleet, a, iterations=1, gate=GATE, tentative_blocks_adoption=True)
    for name in TrackTable._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(blocked, name)), np.asarray(getattr(fleet, name))
        )
    # share="all" shares tentative tracks too: they fuse with agent 1's copy.
    everything = run_consensus(fleet, a, iterations=1, gate=GATE, share="all")
    assert not np.array_equal(np.asarray(everything.mean[0, 0]), np.asarray(fleet.mean[0, 0]))
    assert int(everything.status[0, 0]) == TENTATIVE


def test_far_apart_tracks_are_not_fused_and_disconnected_agents_untouched():
    rng = np.random.default_rng(10)
    c = random_spd(rng)
    fleet = make_fleet(
        3,
        {
            0: [(0, [0.0, 0.0, 0.0, 0.0], c, CONFIRMED, 1)],
            1: [(0, [30.0, 0.0, 0.0, 0.0], c, CONFIRMED, 1)],  # same label, beyond the gate
            2: [(0, [0.0, 0.0, 0.0, 0.0], c, CONFIRMED, 5), (1, [30.0, 0, 0, 0], c, TENTATIVE, 6)],
        },
    )
    a = jnp.asarray(np_adj([(0, 1)], 3))
    out = run_consensus(fleet, a, iterations=1, gate=GATE)
    assert_table_slot_equal(out, fleet, 0, 0)
    assert_table_slot_equal(out, fleet, 1, 0)
    # Each adopted the other's track as a separate target.
    np.testing.assert_array_equal(np.asarray(out.mean[0, 1]), np.asarray(fleet.mean[1, 0]))
    np.testing.assert_array_equal(np.asarray(out.mean[1, 1]), np.asarray(fleet.mean[0, 0]))
    for name in TrackTable._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(out, name)[2]), np.asarray(getattr(fleet, name)[2])
        )


def test_full_table_drops_adoptions_and_zero_iterations_is_identity():
    rng = np.random.default_rng(11)
    rows = [(s, [10.0 * s, 0, 0, 0], random_spd(rng), CONFIRMED, s) for s in range(T_CAP)]
    fleet = make_fleet(3, {0: rows, 1: [(0, [100.0, 100.0, 0, 0], np.eye(4), CONFIRMED, 9)]})
    a = jnp.asarray(np_adj([(0, 1)], 3))
    out = run_consensus(fleet, a, iterations=1, gate=GATE)
    for s in range(T_CAP):
        assert_table_slot_equal(out, fleet, 0, s)  # no room: agent 1's track is not adopted
    assert int((np.asarray(out.status[1]) != EMPTY).sum()) == T_CAP  # agent 1 fills its table
    same = consensus(fleet, a, iterations=0, gate=GATE)  # returns its input: nothing to run
    assert same is fleet


def test_consensus_validates_parameters():
    fleet = make_fleet(3, {})
    a = jnp.zeros((3, 3), bool)
    with pytest.raises(ValueError, match="iterations"):
        consensus(fleet, a, iterations=-1, gate=GATE)
    with pytest.raises(ValueError, match="iterations"):
        consensus(fleet, a, iterations=1.5, gate=GATE)
    with pytest.raises(ValueError, match="weights"):
        consensus(fleet, a, iterations=1, gate=GATE, weights="uniform")
    with pytest.raises(ValueError, match="share"):
        consensus(fleet, a, iterations=1, gate=GATE, share="tentative")
    with pytest.raises(ValueError, match="gate"):
        consensus(fleet, a, iterations=1, gate=-2.0)


# --------------------------------------------------------------------------------------------
# compiled vs eager
# --------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_jit_matches_unjitted():
    rng = np.random.default_rng(12)
    fleet = make_fleet(
        3,
        {
            0: [
                (0, [0.0, 0.0, 1.0, 0.0], random_spd(rng), CONFIRMED, 1),
                (2, [20.0, 0.0, 0.0, 0.0], random_spd(rng), TENTATIVE, 2),
            ],
            1: [
                (1, [0.3, -0.2, 1.0, 0.1], random_spd(rng), CONFIRMED, 3),
                (0, [-20.0, 5.0, 0.0, 0.0], random_spd(rng), CONFIRMED, 4),
            ],
            2: [(3, [0.1, 0.2, 0.9, 0.0], random_spd(rng), CONFIRMED, 5)],
        },
    )
    a = jnp.asarray(np_adj([(0, 1), (1, 2)], 3))
    kwargs = dict(iterations=1, weights="metropolis", gate=GATE)
    # the program of test_two_holders_give_one_adopted_copy_with_renormalised_average (same
    # shapes and static arguments): compiled once per session
    compiled = run_consensus(fleet, a, **kwargs)
    with jax.disable_jit():
        eager = consensus(fleet, a, **kwargs)
    for name in TrackTable._fields:
        x, y = np.asarray(getattr(compiled, name)), np.asarray(getattr(eager, name))
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-5, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
    # Sanity: the scenario exercised fusion and adoption.
    assert (np.asarray(compiled.status) == CONFIRMED).sum() > 3


# ---------------------------------------------------------------------------------------------
# entry-level closed forms (shared with the fused Q kernel) against the matrix builders
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["paper", "metropolis"])
def test_weights_from_degrees_batched_equals_matrix_builder(x64, kind):
    """``W`` from degrees over a trailing batch axis (the fused kernel's ``[n, n, B]`` layout,
    its element-wise row sum) equals ``consensus_weights`` of each batch member's graph, and
    that equals the numpy reference; ``consensus_power`` is the matrix power."""
    from references import numpy_qvalue as ref

    from jaxmtt.consensus.graph import consensus_power, weights_from_degrees, within_range

    rng = np.random.default_rng(5)
    n, B, d_c = 4, 6, 12.0
    pos = rng.uniform(0.0, 25.0, size=(B, n, 2))
    px, py = jnp.asarray(pos[..., 0].T), jnp.asarray(pos[..., 1].T)  # [n, B]
    dx, dy = px[:, None, :] - px[None, :, :], py[:, None, :] - py[None, :, :]
    eye = jnp.eye(n, dtype=bool)[:, :, None]
    adj = within_range(dx * dx + dy * dy, d_c) & ~eye
    deg = jnp.sum(adj, axis=1).astype(px.dtype)

    def row_sum(off):
        return off[:, 0] + off[:, 1] + off[:, 2] + off[:, 3]

    W = np.asarray(weights_from_degrees(adj, deg, eye, kind, row_sum=row_sum))
    A = np.asarray(
        consensus_power(jnp.asarray(W), 3, matmul=lambda w, a: jnp.einsum("ijb,jkb->ikb", w, a))
    )
    for b in range(B):
        want = np.asarray(consensus_weights(proximity_graph(jnp.asarray(pos[b]), d_c), kind))
        np.testing.assert_allclose(W[..., b], want, rtol=1e-15)
        np.testing.assert_allclose(want, ref.weights(pos[b], d_c, kind), rtol=1e-15)
        np.testing.assert_allclose(A[..., b], np.linalg.matrix_power(want, 3), rtol=1e-12)
        np.testing.assert_allclose(np.asarray(consensus_power(jnp.asarray(want), 3)), A[..., b])
    links = np.asarray(adj)[~np.eye(n, dtype=bool)]
    assert links.any() and not links.all()  # some graphs neither empty nor complete


def _big_fleet(rng, n, t_cap, occupied, n_targets=40):
    """Fleet tables of ``t_cap`` slots, ``occupied[i]`` confirmed tracks of random targets each."""
    targets = rng.uniform(0.0, 60.0, (n_targets, 2))
    mean = np.zeros((n, t_cap, 4), np.float32)
    cov = np.broadcast_to(np.eye(4, dtype=np.float32), (n, t_cap, 4, 4)).copy()
    status = np.zeros((n, t_cap), np.int32)
    label = -np.ones((n, t_cap), np.int32)
    for i in range(n):
        slots = np.sort(rng.choice(t_cap, occupied[i], replace=False))
        who = rng.choice(n_targets, occupied[i], replace=False)
        for s, k in zip(slots, who, strict=True):
            mean[i, s, :2] = targets[k] + rng.normal(0.0, 0.5, 2)
            mean[i, s, 2:] = rng.normal(0.0, 1.0, 2)
            a = rng.normal(size=(4, 4))
            cov[i, s] = (0.5 * np.eye(4) + 0.05 * a @ a.T).astype(np.float32)
            status[i, s] = CONFIRMED if rng.uniform() < 0.8 else TENTATIVE
            label[i, s] = k if rng.uniform() < 0.5 else -1
    return TrackTable(
        mean=jnp.asarray(mean),
        cov=jnp.asarray(cov),
        status=jnp.asarray(status),
        history=jnp.zeros((n, t_cap, WINDOW), bool),
        n_counted=jnp.zeros((n, t_cap), jnp.int32),
        label=jnp.asarray(label),
    )


_ACTIVE_RUN = partial(
    consensus, iterations=3, weights="metropolis", gate=GATE, tentative_blocks_adoption=True
)
#: one compiled whole-table consensus and one compiled active-slots consensus, each shared by
#: both cases (same shapes; the adjacency is an argument, not a closure constant)
_WHOLE_TABLE = jax.jit(lambda t, adj: _ACTIVE_RUN(t, adj))
_ON_ACTIVE_SLOTS = jax.jit(
    lambda t, adj: on_active_slots(lambda x, slots: _ACTIVE_RUN(x, adj, slots=slots), t)
)


@pytest.mark.jitted
@pytest.mark.parametrize(
    ("occupied", "tier"),
    [((5, 9, 12, 3), 0), ((30, 31, 25, 31), 1)],
    ids=["first-size", "next-size"],
)
def test_consensus_on_active_slots_equals_whole_table_bit_for_bit(occupied, tier):
    """``fleet.on_active_slots``: the consensus on the occupied + first EMPTY slots of a
    96-slot table, written back, is the consensus of the whole table; with tables near a size
    (second case) adoptions need more slots and the next size runs (``tier``: the size that
    runs, from the tables after the step). Four agents, one link missing: the second case's
    three iterations cost seconds of run time per agent at XLA level 0."""
    tiers = slot_tiers(96)
    assert len(tiers) >= 2
    rng = np.random.default_rng(7)
    n = len(occupied)
    tables = _big_fleet(rng, n, 96, occupied)
    adj = jnp.asarray(np.ones((n, n), bool) & ~np.eye(n, dtype=bool))
    adj = adj.at[0, n - 1].set(False).at[n - 1, 0].set(False)
    whole = _WHOLE_TABLE(tables, adj)
    active = _ON_ACTIVE_SLOTS(tables, adj)
    for a, b in zip(active, whole, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the first size fits the tables before the step; a size of k slots keeps an EMPTY slot
    # after it iff fewer than k are occupied then, so the sizes run up to number `tier`
    assert max(occupied) < tiers[0]
    after = int(np.max(np.sum(np.asarray(whole.status) != EMPTY, axis=-1)))
    assert sum(after >= k for k in tiers) == tier, after
