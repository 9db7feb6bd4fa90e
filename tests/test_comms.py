"""Communication faults: message loss, agent dropout, bandwidth (``docs/consensus.md``).

``consensus`` is compiled at the call site (:func:`run_consensus`, as in ``test_consensus.py``),
with one shape (n = 3 agents, T = 4 slots, L = 2 iterations) and two static variants: without
faults, and with per-iteration links and a bandwidth of ``K_MSG = 2`` tracks (which binds only
where an agent holds more than two). One compiled closed loop (parking, base policy, with
faults) serves every closed-loop check, beside the fault-free program it is compared with (the
program ``test_closed_loop.py`` compiles too: same shape, shared in one worker).
"""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_consensus import make_fleet, random_spd  # the same fleet builders, T = 4, W = 5

from jaxmtt.config import ConfigError, ConsensusConfig, ScenarioError, ScenarioWarning
from jaxmtt.config.builtin_scenarios import builtin
from jaxmtt.config.toml_io import scenario_from_dict
from jaxmtt.consensus import (
    consensus,
    consensus_weights,
    dropout_active,
    link_losses,
    message_tracks,
    proximity_graph,
)
from jaxmtt.numbers import number_paths, split
from jaxmtt.types import CONFIRMED, EMPTY, TrackTable

GATE = 9.21
L = 2

_consensus_jit = jax.jit(
    consensus,
    static_argnames=(
        "iterations",
        "weights",
        "share",
        "tentative_blocks_adoption",
        "max_tracks_per_message",
    ),
)


#: The bandwidth of the lossy variant of :func:`run_consensus`.
K_MSG = 2


def run_consensus(fleet, adj, links=None):
    """``consensus`` compiled at the call site (see ``test_consensus.run_consensus``): fault-free,
    or with ``links`` and at most :data:`K_MSG` tracks per message."""
    kw = {} if links is None else {"links": links, "max_tracks_per_message": K_MSG}
    with jax.disable_jit(False):
        return _consensus_jit(fleet, adj, iterations=L, weights="metropolis", gate=GATE, **kw)


def compiled(fn, *args, static=()):
    """``jax.jit(fn)(*args)``: one compile instead of op-by-op execution of many primitives."""
    with jax.disable_jit(False):
        return jax.jit(fn, static_argnums=static)(*args)


def shared_fleet(rng):
    """Three agents holding the same two targets under the same labels (7 and 8), noisy."""
    truth = np.array([[0.0, 0.0, 1.0, 0.5], [40.0, 10.0, -1.0, 0.0]])
    tracks = {
        i: [
            (k, truth[k] + rng.normal(scale=0.3, size=4), random_spd(rng), CONFIRMED, 7 + k)
            for k in range(2)
        ]
        for i in range(3)
    }
    return make_fleet(3, tracks)


def assert_tables_equal(a, b):
    for name in TrackTable._fields:
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))


FULL = np.ones((3, 3), bool) & ~np.eye(3, dtype=bool)


# --------------------------------------------------------------------------------------------
# message loss
# --------------------------------------------------------------------------------------------


def test_link_losses_symmetric_with_the_right_rate():
    key = jax.random.PRNGKey(3)

    def draw(p):
        return np.asarray(compiled(link_losses, key, 6, 200, p, static=(1, 2)))

    up = draw(0.3)
    assert up.shape == (200, 6, 6)
    np.testing.assert_array_equal(up, np.swapaxes(up, 1, 2))
    assert up[:, np.arange(6), np.arange(6)].all()
    pairs = up[:, *np.triu_indices(6, 1)]  # 200 x 15 independent links
    se = np.sqrt(0.3 * 0.7 / pairs.size)
    assert abs((~pairs).mean() - 0.3) < 4 * se
    assert draw(0.0).all()
    none = draw(1.0)
    assert not none[:, *np.triu_indices(6, 1)].any()


def test_metropolis_stays_doubly_stochastic_under_random_loss():
    rng = np.random.default_rng(0)
    n, patterns = 7, 40
    upper = np.triu(rng.uniform(size=(patterns, n, n)) < rng.uniform(0.2, 1.0, (patterns, 1, 1)), 1)
    adj = upper | np.swapaxes(upper, 1, 2)
    up = compiled(link_losses, jax.random.PRNGKey(1), n, patterns, 0.4, static=(1, 2))
    alive = adj & np.asarray(up)
    eye = np.eye(n, dtype=bool)

    def weights(kind):
        return np.asarray(compiled(jax.vmap(lambda a: consensus_weights(a, kind)), alive))

    wm = weights("metropolis").astype(np.float64)
    np.testing.assert_allclose(wm.sum(axis=2), 1.0, atol=1e-6)
    np.testing.assert_allclose(wm.sum(axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(wm, np.swapaxes(wm, 1, 2))
    assert (wm >= 0).all() and (wm[~(alive | eye)] == 0).all()
    wp = weights("paper").astype(np.float64)
    np.testing.assert_allclose(wp.sum(axis=2), 1.0, atol=1e-6)  # row-stochastic only
    assert np.abs(wp.sum(axis=1) - 1.0).max() > 0.1


def test_all_links_up_is_bitwise_the_fault_free_consensus():
    """Every link up (and a bandwidth that does not bind: two tracks per agent) gives the
    fault-free consensus bit for bit, although the weights are rebuilt in every iteration."""
    fleet = shared_fleet(np.random.default_rng(1))
    ref = run_consensus(fleet, FULL)
    got = run_consensus(fleet, FULL, np.ones((L, 3, 3), bool))
    assert_tables_equal(got, ref)
    assert not np.array_equal(np.asarray(ref.mean), np.asarray(fleet.mean))  # it did fuse


def test_all_links_lost_is_no_consensus():
    fleet = shared_fleet(np.random.default_rng(2))
    links = link_losses(jax.random.PRNGKey(0), 3, L, 1.0)
    assert_tables_equal(run_consensus(fleet, FULL, links), fleet)


def test_lossy_metropolis_preserves_the_network_average():
    """Every agent holds every track: each lossy iteration is ``X <- W_l X`` with a doubly
    stochastic ``W_l``, so the sum over agents of the information pairs is preserved."""
    fleet = shared_fleet(np.random.default_rng(3))
    links = np.ones((L, 3, 3), bool)
    links[0, 0, 1] = links[0, 1, 0] = False  # iteration 0: the chain 1 - 2 - 0
    links[1, 1, 2] = links[1, 2, 1] = False  # iteration 1: the chain 2 - 0 - 1
    got = run_consensus(fleet, FULL, links)  # two tracks per agent: every track is sent

    def info_sum(t):
        cov = np.asarray(t.cov[:, :2], np.float64)
        om = np.linalg.inv(cov)
        return om.sum(axis=0), np.einsum("ntij,ntj->ti", om, np.asarray(t.mean[:, :2]))

    om0, q0 = info_sum(fleet)
    om1, q1 = info_sum(got)
    np.testing.assert_allclose(om1, om0, rtol=2e-4)
    np.testing.assert_allclose(q1, q0, rtol=2e-4, atol=1e-3)
    np.testing.assert_array_equal(np.asarray(got.label), np.asarray(fleet.label))


# --------------------------------------------------------------------------------------------
# dropout
# --------------------------------------------------------------------------------------------


def test_dropout_active_intervals():
    rows = ((1, 2.0, 4.0), (1, 6.0, 7.0), (0, 0.0, 1.0))
    for t, want in [(0.0, [0, 1, 1]), (1.0, [1, 1, 1]), (2.0, [1, 0, 1]), (3.9, [1, 0, 1])]:
        np.testing.assert_array_equal(np.asarray(dropout_active(t, rows, 3)), np.bool_(want))
    np.testing.assert_array_equal(np.asarray(dropout_active(4.0, rows, 3)), [True] * 3)
    np.testing.assert_array_equal(np.asarray(dropout_active(6.5, rows, 3)), [True, False, True])
    np.testing.assert_array_equal(np.asarray(dropout_active(6.5, (), 3)), [True] * 3)


def test_dropped_agent_rejoins_with_its_labels():
    """Agents 0, 1, 2 share target A under label 7. Agent 2 leaves: consensus leaves its table
    untouched while 0 and 1 go on fusing; meanwhile its copy of A drifts and it starts a track
    of target B (label 5 = its own). When it rejoins, A is fused back under label 7 in every
    table (no duplicate), and B spreads to 0 and 1 under agent 2's label 5."""
    rng = np.random.default_rng(4)
    a = np.array([0.0, 0.0, 1.0, 0.5])
    b = np.array([40.0, 10.0, -1.0, 0.0])
    tracks = {
        i: [(0, a + rng.normal(scale=0.3, size=4), random_spd(rng), CONFIRMED, 7)] for i in range(3)
    }
    fleet = make_fleet(3, tracks)
    pos = jnp.asarray([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    active = dropout_active(5.0, ((2, 4.0, 8.0),), 3)
    out_adj = proximity_graph(pos, 100.0, active)
    during = run_consensus(fleet, out_adj)
    for name in TrackTable._fields:
        np.testing.assert_array_equal(
            np.asarray(getattr(during, name)[2]), np.asarray(getattr(fleet, name)[2])
        )
    assert not np.array_equal(np.asarray(during.mean[0]), np.asarray(fleet.mean[0]))

    # agent 2 on its own: its copy of A drifts by 0.5 m, it confirms B under its label 5
    drifted = tracks[2][0][1] + np.array([0.5, -0.4, 0.0, 0.0])
    rows = {
        i: [(0, np.asarray(during.mean[i, 0]), np.asarray(during.cov[i, 0]), CONFIRMED, 7)]
        for i in (0, 1)
    }
    rows[2] = [(0, drifted, tracks[2][0][2], CONFIRMED, 7), (1, b, random_spd(rng), CONFIRMED, 5)]
    before = make_fleet(3, rows)
    rejoin_adj = proximity_graph(pos, 100.0, dropout_active(8.0, ((2, 4.0, 8.0),), 3))
    after = run_consensus(before, rejoin_adj)
    label = np.asarray(after.label)
    status = np.asarray(after.status)
    for i in range(3):
        held = sorted(label[i][status[i] == CONFIRMED].tolist())
        assert held == [5, 7], (i, held)  # one copy of each target, the labels kept
    assert label[2, 0] == 7 and label[2, 1] == 5  # agent 2's own slots keep their labels
    # A was fused (agent 2's copy moved toward the others'), not duplicated
    assert not np.array_equal(np.asarray(after.mean[2, 0]), np.asarray(before.mean[2, 0]))


# --------------------------------------------------------------------------------------------
# bandwidth
# --------------------------------------------------------------------------------------------


def test_message_tracks_picks_the_smallest_position_traces():
    traces = np.array([5.0, 1.0, 3.0, 1.0])  # slots 1 and 3 tie: slot 1 first
    cov = np.tile(np.eye(4), (4, 1, 1))
    cov[:, 0, 0] = cov[:, 1, 1] = traces / 2
    cov = jnp.asarray(cov, jnp.float32)
    every = jnp.asarray([True, True, True, True])

    def sent(shared, k):
        return np.asarray(message_tracks(cov, jnp.asarray(shared), k)).tolist()

    assert sent(every, 1) == [False, True, False, False]
    assert sent(every, 2) == [False, True, False, True]
    assert sent(every, 3) == [False, True, True, True]
    assert sent(every, 0) == [True] * 4 and sent(every, 9) == [True] * 4
    assert sent([True, False, True, False], 1) == [False, False, True, False]


def test_bandwidth_sends_only_the_k_chosen_tracks():
    """Agent 0 holds three targets, 1 and 2 none: with two tracks per message, each neighbour
    adopts exactly agent 0's two most precise tracks (the third is never sent)."""
    rows = [
        (s, np.array([20.0 * s, 0.0, 0.0, 0.0]), np.eye(4) * scale, CONFIRMED, 3 * s)
        for s, scale in enumerate((4.0, 1.0, 9.0))
    ]
    fleet = make_fleet(3, {0: rows})
    adj = np.zeros((3, 3), bool)
    adj[0, 1:] = adj[1:, 0] = True  # a star around agent 0: 1 and 2 only hear 0
    got = run_consensus(fleet, adj, np.ones((L, 3, 3), bool))
    for i in (1, 2):
        conf = np.asarray(got.status[i]) == CONFIRMED
        assert sorted(np.asarray(got.label[i])[conf].tolist()) == [0, 3]  # traces 8 and 2
    np.testing.assert_array_equal(np.asarray(got.label[0]), np.asarray(fleet.label[0]))
    for name in TrackTable._fields:  # the unsent track: no copy came back, copied exactly
        np.testing.assert_array_equal(
            np.asarray(getattr(got, name)[0, 2]), np.asarray(getattr(fleet, name)[0, 2])
        )


# --------------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------------


def _load(consensus_table):
    return scenario_from_dict({"base": "parking", "consensus": consensus_table})


@pytest.mark.parametrize(
    "table, message",
    [
        ({"p_loss": 1.5}, r"consensus\.p_loss = 1\.5 is out of range: allowed \[0\.0, 1\.0\]"),
        ({"p_loss": -0.1}, r"consensus\.p_loss = -0\.1 is out of range"),
        (
            {"dropout": [[1, 2.0]]},
            r"consensus\.dropout\[0\] = \[1, 2\.0\]: expected an array of 3 numbers",
        ),
        ({"dropout": [[1, 5.0, 2.0]]}, r"consensus\.dropout\[0\] = .*need t_start < t_end"),
        ({"dropout": [[1.5, 0.0, 2.0]]}, r"consensus\.dropout\[0\]\[0\] must be an integer in"),
        (
            {"dropout": [[3, 0.0, 2.0]]},
            r"consensus\.dropout\[0\]\[0\] = 3 is not an agent: "
            r"allowed 0 to 2",
        ),
        ({"dropout": [[0, -1.0, 2.0]]}, r"consensus\.dropout\[0\]\[1\] = -1\.0 is out of range"),
        (
            {"max_tracks_per_message": -1},
            r"consensus\.max_tracks_per_message = -1 is out of "
            r"range: allowed \[0, 256\]",
        ),
        (
            {"max_tracks_per_message": 2.0},
            r"consensus\.max_tracks_per_message = 2\.0: expected "
            r"an integer",
        ),
    ],
)
def test_bad_settings_name_the_field_and_the_range(table, message):
    with pytest.raises(ScenarioError, match=message):
        _load(table)


def test_config_checks_and_the_faults_flag():
    with pytest.raises(ConfigError, match=r"consensus\.p_loss .*allowed \[0\.0, 1\.0\]"):
        ConsensusConfig(p_loss=2.0)
    assert not ConsensusConfig().faults
    assert ConsensusConfig(p_loss=0.1).faults and ConsensusConfig(max_tracks_per_message=2).faults
    c = ConsensusConfig(dropout=[[1, 2, 3]])
    assert c.dropout == ((1, 2.0, 3.0),) and c.faults
    written = {"base": "parking", "consensus": {"iterations": 0, "max_tracks_per_message": 2}}
    with pytest.warns(ScenarioWarning, match=r"consensus\.max_tracks_per_message is ignored"):
        scenario_from_dict(written, warn_ignored=True)


def test_no_faults_keep_the_hash_the_program_and_the_numbers():
    """Without faults a scenario has the shape and numbers (so the compiled program and the
    trial files) and the hash it had before the fault settings existed; loss as data shares
    one program across loss probabilities."""
    park = builtin("parking")
    same = _load({"p_loss": 0.0, "dropout": [], "max_tracks_per_message": 0})
    assert same.config_hash() == park.config_hash()
    shape, numbers = split(park)
    shape0, numbers0 = split(same)
    assert shape0 == shape and len(numbers0) == len(numbers)
    assert all(np.array_equal(a, b) for a, b in zip(numbers0, numbers, strict=True))
    assert not any(p.startswith("consensus.p_loss") for p in number_paths(park))
    lossy = [split(_load({"p_loss": p}))[0] for p in (0.1, 0.5)]
    assert lossy[0] == lossy[1] and lossy[0] != shape0
    assert "consensus.p_loss" in number_paths(_load({"p_loss": 0.1}))
    faulty = _load({"p_loss": 0.1, "dropout": [[2, 1.0, 3.0]], "max_tracks_per_message": 2})
    assert faulty.config_hash() != park.config_hash()
    assert scenario_from_dict(faulty.to_dict()).config_hash() == faulty.config_hash()
    assert json.loads(json.dumps(faulty.to_dict()))["consensus"]["dropout"] == [[2, 1.0, 3.0]]


# --------------------------------------------------------------------------------------------
# the closed loop (one program with faults, compared with the fault-free one)
# --------------------------------------------------------------------------------------------

EPOCHS = 12  # as test_closed_loop.py: the fault-free program is the one it compiles
DROP = (2, 2.1, 4.1)  # agent 2 out for the sensing instants 2.2 .. 4.0 s


@pytest.fixture(scope="module")
def closed_loop():
    from jaxmtt.experiments.executor import scenario_numbers, trial_program, trial_truth
    from jaxmtt.sim.closed_loop import trial_key

    park = builtin("parking")
    park = dataclasses.replace(park, sim=dataclasses.replace(park.sim, epochs=EPOCHS))
    faulty = dataclasses.replace(
        park, consensus=dataclasses.replace(park.consensus, p_loss=0.3, dropout=(DROP,))
    )
    shape, numbers = scenario_numbers(faulty)
    paths = number_paths(faulty)

    def with_numbers(**values):
        nums = list(numbers)
        for path, v in values.items():
            nums[paths.index(path)] = np.asarray(v, nums[paths.index(path)].dtype)
        return tuple(nums)

    key = trial_key(0, 0)
    program = trial_program(shape, "base")
    plain_shape, plain_numbers = scenario_numbers(park)
    with jax.disable_jit(False):
        truth = trial_truth(park, 0, 0)
        run = {
            "faulty": program(key, truth, numbers),
            "again": program(key, truth, numbers),
            "lost": program(key, truth, with_numbers(**{"consensus.p_loss": 1.0})),
            "off": program(
                key,
                truth,
                with_numbers(
                    **{
                        "consensus.p_loss": 0.0,
                        "consensus.dropout[0][1]": 1e6,
                        "consensus.dropout[0][2]": 2e6,
                    }
                ),
            ),
            "plain": trial_program(plain_shape, "base")(key, truth, plain_numbers),
        }
    return jax.tree.map(np.asarray, run)


def _labels(res, epoch, agent):
    conf = res.tables.status[epoch, agent] == CONFIRMED
    return set(res.tables.label[epoch, agent][conf].tolist())


@pytest.mark.jitted
def test_closed_loop_fault_program_without_faults_is_the_plain_trial(closed_loop):
    for a, b in zip(
        jax.tree.leaves(closed_loop["off"]), jax.tree.leaves(closed_loop["plain"]), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(
        jax.tree.leaves(closed_loop["faulty"]), jax.tree.leaves(closed_loop["again"]), strict=True
    ):
        np.testing.assert_array_equal(a, b)  # same seed, same trial
    assert not np.array_equal(closed_loop["faulty"].tables.mean, closed_loop["plain"].tables.mean)


@pytest.mark.jitted
def test_closed_loop_no_information_crosses_a_lost_link(closed_loop):
    """``p_loss = 1``: every confirmed label an agent holds is its own (label % n = agent)."""
    res = closed_loop["lost"]
    for e in range(EPOCHS):
        for i in range(3):
            assert all(lab % 3 == i for lab in _labels(res, e, i)), (e, i)
    # with the links working (p_loss = 0.3) labels do cross
    res = closed_loop["faulty"]
    assert any(lab % 3 != i for e in range(EPOCHS) for i in range(3) for lab in _labels(res, e, i))


@pytest.mark.jitted
def test_closed_loop_dropped_agent_hears_nothing(closed_loop):
    """While agent 2 is out (epochs ending at 3 s and 4 s) it adopts no other agent's track."""
    res = closed_loop["faulty"]
    before = set(res.tables.label[1, 2][res.tables.status[1, 2] != EMPTY].tolist())
    for e in (2, 3):
        held = set(res.tables.label[e, 2][res.tables.status[e, 2] != EMPTY].tolist())
        assert all(lab in before or lab % 3 == 2 for lab in held), (e, held, before)
