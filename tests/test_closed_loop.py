"""Closed loop on the parking scenario with the base policy (compiled; one compile per config)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.config.toml_io import load_scenario
from jaxmtt.consensus import consensus, proximity_graph
from jaxmtt.planning.policies import make_policy
from jaxmtt.sim.closed_loop import simulate, trial_key
from jaxmtt.tracks.management import empty_table
from jaxmtt.types import CONFIRMED, TrackTable
from jaxmtt.world.occlusion import make_occlusion, occluded_batch

EPOCHS = 12


@pytest.fixture(scope="module")
def parking():
    sc = load_scenario("parking")
    return dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, epochs=EPOCHS))


@pytest.fixture(scope="module")
def runs(parking):
    decide = make_policy("base", parking)
    fn = jax.jit(lambda k: simulate(k, parking, decide))
    with jax.disable_jit(False):
        res = [jax.block_until_ready(fn(trial_key(0, k))) for k in range(3)]
        again = jax.block_until_ready(fn(trial_key(0, 1)))
    return fn, res, again


@pytest.mark.jitted
def test_one_compilation_across_epochs_and_trials(runs):
    fn, res, _ = runs
    assert fn._cache_size() == 1
    assert len(res) == 3


@pytest.mark.jitted
def test_same_key_same_trial_bitwise(runs):
    _, res, again = runs
    for a, b in zip(jax.tree.leaves(res[1]), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # different trials differ (noise), but share the route draw (truth_seed)
    np.testing.assert_array_equal(np.asarray(res[0].truth.pos), np.asarray(res[1].truth.pos))
    assert not np.array_equal(np.asarray(res[0].tables.mean), np.asarray(res[1].tables.mean))


@pytest.mark.jitted
def test_numbers_as_data_give_the_trial_of_a_static_scenario(runs, parking):
    """The executor's trial program (numbers and truth as arguments, jaxmtt.numbers) gives the
    trial of the program with every number compiled in, to float32 rounding."""
    from jaxmtt.experiments.executor import trial_function

    _, res, _ = runs
    with jax.disable_jit(False):
        new = jax.block_until_ready(trial_function(parking, "base", 0)(trial_key(0, 1), 1))
    np.testing.assert_array_equal(np.asarray(new.truth.pos), np.asarray(res[1].truth.pos))
    np.testing.assert_array_equal(np.asarray(new.n_confirmed), np.asarray(res[1].n_confirmed))
    np.testing.assert_allclose(np.asarray(new.agent_pos), np.asarray(res[1].agent_pos), atol=1e-4)
    np.testing.assert_allclose(np.asarray(new.ospa_fleet), np.asarray(res[1].ospa_fleet), atol=1e-3)


@pytest.mark.jitted
def test_tracks_finite_pd_and_targets_confirmed(runs, parking):
    _, res, _ = runs
    for r in res:
        conf = np.asarray(r.tables.status) == CONFIRMED
        cov = np.asarray(r.tables.cov)[conf]
        assert np.all(np.isfinite(cov)) and np.all(np.isfinite(np.asarray(r.tables.mean)))
        assert np.all(np.linalg.eigvalsh(cov) > 0)
        # By the end of the first epoch (5 scans) the targets in the initial views are
        # confirmed, and the fleet error stays far below the cut-off while they are in view.
        assert np.asarray(r.n_confirmed)[0].min() >= 2
        ospa = np.asarray(r.ospa_fleet)
        assert np.all(ospa <= 40.0 + 1e-4)
        assert np.median(ospa[1:8]) < 10.0


@pytest.mark.jitted
def test_agents_move_and_respect_speed(runs, parking):
    _, res, _ = runs
    r = res[0]
    pos = np.asarray(r.agent_pos)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=-1) / parking.sim.dt
    assert step.max() <= 5.0 + 1e-4
    assert step.max() > 0.5  # the base policy does fly


def test_occluded_targets_produce_no_measurement():
    from jaxmtt.sensors.camera import CameraParams, measure

    occ = make_occlusion([[10.0, 65.0, 37.0, 42.0]])
    targets = jnp.array([[20.0, 39.0], [20.0, 45.0]])  # first inside vegetation
    vis = ~occluded_batch(occ, targets)
    np.testing.assert_array_equal(vis, [False, True])
    cam = CameraParams(jnp.float32(30.0), jnp.float32(0.1), jnp.float32(2.0))
    sensor = jnp.array([20.0, 40.0])

    def scan(k):  # which slots hold target measurements, and their targets
        return measure(jax.random.PRNGKey(k), sensor, targets, vis, cam, p_d=1.0, max_meas=4)[1:]

    # the scans of 4 keys as one compiled, vmapped program (the draws of 4 eager calls, without
    # a first-shape compile of every primitive of the camera model)
    with jax.disable_jit(False):
        from_ts, srcs = (np.asarray(a) for a in jax.jit(jax.vmap(scan))(jnp.arange(4)))
    for from_t, src in zip(from_ts, srcs, strict=True):
        assert 0 not in src[from_t]
        assert 1 in src[from_t]


@pytest.mark.jitted
def test_track_survives_short_crossing_of_vegetation():
    """A target walks across a 5 m vegetation strip; its track is kept by prediction."""
    from jaxmtt.config import TrackerConfig
    from jaxmtt.models.motion import ncv_matrices
    from jaxmtt.sensors.camera import CameraParams, measure
    from jaxmtt.tracks.tracker import tracker_step

    cfg = TrackerConfig(max_tracks=6, max_meas=4)
    occ = make_occlusion([[10.0, 65.0, 37.0, 42.0]])
    cam = CameraParams(jnp.float32(30.0), jnp.float32(0.1), jnp.float32(2.0))
    F, Q = (jnp.asarray(a, jnp.float32) for a in ncv_matrices(0.2, 1.0))
    sensor = jnp.array([30.0, 40.0])
    dt, v = 0.2, 1.5

    @jax.jit
    def step(table, lab, key, target):
        vis = ~occluded_batch(occ, target[None])
        scan, _, _ = measure(key, sensor, target[None], vis, cam, p_d=1.0, max_meas=4)
        return tracker_step(
            table, lab, scan, sensor, cam, occ, F, Q, agent_id=0, n_agents=1, cfg=cfg
        )

    table, lab = empty_table(cfg.max_tracks, cfg.window), jnp.int32(0)
    labels, hidden = [], []
    for k in range(60):  # 12 s from y = 30 to y = 48: about 3.3 s under the trees
        target = jnp.array([30.0, 30.0 + v * dt * k])
        table, lab, _ = step(table, lab, jax.random.PRNGKey(k), target)
        conf = np.asarray(table.status) == CONFIRMED
        hidden.append(bool(occluded_batch(occ, target[None])[0]))
        labels.append(set(np.asarray(table.label)[conf].tolist()))
    assert any(hidden)
    # the same single confirmed label from confirmation to the end: no loss, no re-birth
    first = next(i for i, s in enumerate(labels) if s)
    assert all(s == labels[first] and len(s) == 1 for s in labels[first:])


def _shared_target_fleet(n=3):
    """n agents each holding one confirmed track of the same target, with different covariances."""
    one = empty_table(4, 5)
    rng = np.random.default_rng(0)
    means, covs = [], []
    for i in range(n):
        A = rng.normal(size=(4, 4))
        covs.append(A @ A.T + (1 + 3 * i) * np.eye(4))
        means.append(np.array([10.0, 5.0, 1.0, 0.0]) + rng.normal(scale=0.2, size=4))
    tabs = []
    for i in range(n):
        t = one._replace(
            mean=one.mean.at[0].set(jnp.asarray(means[i], jnp.float32)),
            cov=one.cov.at[0].set(jnp.asarray(covs[i], jnp.float32)),
            status=one.status.at[0].set(CONFIRMED),
            label=one.label.at[0].set(i),
        )
        tabs.append(t)
    return TrackTable(*(jnp.stack(x) for x in zip(*tabs, strict=True)))


@pytest.mark.jitted
def test_consensus_brings_information_traces_closer():
    fleet = _shared_target_fleet()
    adj = proximity_graph(jnp.array([[0.0, 0.0], [50.0, 0.0], [0.0, 50.0]]), 200.0)
    assert bool(jnp.all(adj | jnp.eye(3, dtype=bool)))

    def traces(tab):
        return np.array([np.trace(np.linalg.inv(np.asarray(tab.cov[i, 0]))) for i in range(3)])

    before = traces(fleet)
    after = traces(jax.jit(lambda f: consensus(f, adj, iterations=5, gate=1e6))(fleet))
    assert np.ptp(after) < 0.05 * np.ptp(before)


@pytest.fixture(scope="module")
def cluttered(parking):
    """A 3-epoch trial with clutter (1.25 false alarms per 625 m^2 view and scan), once with
    each association; the same key, so the same truth and the same scans."""
    base = dataclasses.replace(parking, sim=dataclasses.replace(parking.sim, epochs=3))
    out = {}
    with jax.disable_jit(False):
        for assoc in ("exact", "lbp"):
            sc = dataclasses.replace(
                base,
                sim=dataclasses.replace(base.sim, clutter_rate=0.002),
                # 4 targets + the clutter budget ceil(1.25 + 3 sqrt(1.25)) = 5 (Scenario check)
                tracker=dataclasses.replace(base.tracker, association=assoc, max_meas=9),
            )
            fn = jax.jit(lambda k, sc=sc: simulate(k, sc, make_policy("base", sc)))
            out[assoc] = jax.block_until_ready(fn(trial_key(0, 0)))
    return base, out


def _track_target_distances(res, steps, e, a):
    """Distances [confirmed tracks, targets] of agent ``a``'s table at the end of epoch ``e``."""
    conf = np.asarray(res.tables.status[e, a]) == CONFIRMED
    tracks = np.asarray(res.tables.mean[e, a])[conf, :2]
    targets = np.asarray(res.truth.pos[(e + 1) * steps])
    return np.linalg.norm(tracks[:, None] - targets[None], axis=-1)


@pytest.mark.jitted
@pytest.mark.parametrize("assoc", ["exact", "lbp"])
def test_clutter_closed_loop_keeps_the_targets(cluttered, assoc):
    """Clutter reaches the trackers (false tracks get confirmed: more confirmed tracks than
    targets), and the targets in view stay held all the same: every agent holds the three
    targets of the initial views within 2 m at the end of every epoch (the clutter-free trackers
    hold them within about 1 m; a track dragged by clutter, or lost to it, breaks this)."""
    base, out = cluttered
    res = out[assoc]
    conf = np.asarray(res.tables.status) == CONFIRMED
    assert np.all(np.isfinite(np.asarray(res.tables.mean)[conf]))
    assert np.all(np.linalg.eigvalsh(np.asarray(res.tables.cov)[conf]) > 0)
    n_targets = np.asarray(res.truth.pos).shape[1]
    assert np.asarray(res.n_confirmed).max() > n_targets  # false tracks: clutter was drawn
    steps = base.sim.steps_per_epoch
    for e in range(base.sim.epochs):
        for a in range(len(base.agents)):
            held = _track_target_distances(res, steps, e, a).min(axis=0) < 2.0
            assert held.sum() >= 3, (e, a, held)


@pytest.mark.jitted
def test_clutter_exact_and_lbp_associations_agree(cluttered):
    """On these sparse scans (at most a few measurements per gate) loopy belief propagation
    converges to the exact JPDA marginals: the same key gives the same truth, the same track
    statuses, and track means within 5 cm over the whole trial (measured: 1.3 mm)."""
    _, out = cluttered
    ex, lbp = out["exact"], out["lbp"]
    np.testing.assert_array_equal(np.asarray(ex.truth.pos), np.asarray(lbp.truth.pos))
    np.testing.assert_array_equal(np.asarray(ex.tables.status), np.asarray(lbp.tables.status))
    conf = np.asarray(ex.tables.status) == CONFIRMED
    np.testing.assert_allclose(
        np.asarray(ex.tables.mean)[conf], np.asarray(lbp.tables.mean)[conf], atol=0.05
    )
