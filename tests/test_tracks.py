"""Track management: M-of-N confirmation, deletion, the counting rule, birth, labels."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.config import TrackerConfig
from jaxmtt.models.motion import ncv_matrices
from jaxmtt.sensors.camera import CameraParams, noise_cov
from jaxmtt.tracks.management import birth, confirm_and_delete, empty_table, record_scan
from jaxmtt.tracks.tracker import tracker_step
from jaxmtt.types import CONFIRMED, EMPTY, TENTATIVE, Scan
from jaxmtt.world.occlusion import make_occlusion

CFG = TrackerConfig(max_tracks=6, max_meas=4)
CAM = CameraParams(fov=jnp.float32(20.0), alpha=jnp.float32(0.1), r0=jnp.float32(2.0))
F, Q = (jnp.asarray(a, jnp.float32) for a in ncv_matrices(0.2, 1.0))
NO_OCC = make_occlusion([])


def _scan(points):
    z = np.zeros((CFG.max_meas, 2), np.float32)
    valid = np.zeros(CFG.max_meas, bool)
    for i, p in enumerate(points):
        z[i], valid[i] = p, True
    return Scan(jnp.asarray(z), jnp.asarray(valid))


@functools.cache
def _step(cfg, agent_id=1, n_agents=3):
    """The tracker step compiled once per configuration (behavioural tests run compiled)."""
    return jax.jit(
        lambda t, lab, s, p, occ: tracker_step(
            t, lab, s, p, CAM, occ, F, Q, agent_id=agent_id, n_agents=n_agents, cfg=cfg
        )
    )


def _run(scans, sensor_positions, occ=NO_OCC, cfg=CFG, occ_from=None):
    """Run the tracker over scans; ``occ`` applies from scan ``occ_from`` on (default: all)."""
    table = empty_table(cfg.max_tracks, cfg.window)
    lab = jnp.int32(0)
    out = []
    step = _step(cfg)
    for k, (scan, sp) in enumerate(zip(scans, sensor_positions, strict=True)):
        use = occ if (occ_from is None or k >= occ_from) else NO_OCC
        table, lab, diag = step(table, lab, scan, jnp.asarray(sp, jnp.float32), use)
        out.append((table, diag))
    return out


@pytest.mark.jitted
def test_two_of_three_confirms_and_one_of_three_does_not():
    target = [5.0, 5.0]
    sensor = [0.0, 0.0]
    # detected, missed, detected -> confirmed at the third scan
    out = _run([_scan([target]), _scan([]), _scan([target])], [sensor] * 3)
    statuses = [int(np.max(np.asarray(t.status))) for t, _ in out]
    assert statuses == [TENTATIVE, TENTATIVE, CONFIRMED]
    # detected once then missed twice (visible) -> tentative deleted
    out = _run([_scan([target]), _scan([]), _scan([])], [sensor] * 3)
    assert int(np.max(np.asarray(out[1][0].status))) == TENTATIVE
    assert np.all(np.asarray(out[2][0].status) == EMPTY)


@pytest.mark.jitted
def test_confirmed_track_deleted_after_five_visible_misses():
    target = [3.0, -2.0]
    sensor = [0.0, 0.0]
    out = _run([_scan([target])] * 3 + [_scan([])] * 5, [sensor] * 8)
    st = [int(np.max(np.asarray(t.status))) for t, _ in out]
    assert st[2] == CONFIRMED
    assert st[3:7] == [CONFIRMED] * 4  # 1..4 misses: kept
    assert st[7] == EMPTY  # fifth visible miss: deleted


@pytest.mark.jitted
def test_track_out_of_view_is_not_deleted_by_misses():
    target = [3.0, -2.0]
    near, far = [0.0, 0.0], [200.0, 200.0]
    out = _run([_scan([target])] * 3 + [_scan([])] * 12, [near] * 3 + [far] * 12)
    table, diag = out[-1]
    assert int(np.max(np.asarray(table.status))) == CONFIRMED
    assert not np.any(np.asarray(diag.counted))  # out of view: scans did not count
    slot = int(np.argmax(np.asarray(table.status)))
    assert int(table.n_counted[slot]) == 3  # only the three visible scans


@pytest.mark.jitted
def test_occluded_track_is_not_counted_and_survives():
    target = [3.0, -2.0]
    occ = make_occlusion([[-10.0, 10.0, -10.0, 10.0]])
    scans = [_scan([target])] * 3 + [_scan([])] * 12
    out = _run(scans, [[0.0, 0.0]] * 15, occ=occ, occ_from=3)
    table, diag = out[-1]
    assert int(np.max(np.asarray(table.status))) == CONFIRMED
    assert not np.any(np.asarray(diag.counted))


@pytest.mark.jitted
def test_covariance_growth_deletes_track():
    target = [3.0, -2.0]
    cfg = TrackerConfig(max_tracks=6, max_meas=4, max_pos_cov_trace=30.0)
    out = _run(
        [_scan([target])] * 3 + [_scan([])] * 40, [[0.0, 0.0]] * 3 + [[500.0, 0.0]] * 40, cfg=cfg
    )
    traces = []
    for table, _ in out:
        occ = np.asarray(table.status) != EMPTY
        if occ.any():
            traces.append(float(np.max(np.asarray(table.cov)[occ][:, [0, 1], [0, 1]].sum(-1))))
    assert all(t <= 30.0 for t in traces)
    assert int(np.max(np.asarray(out[-1][0].status))) == EMPTY


def test_birth_initial_state_labels_and_capacity():
    table = empty_table(3, CFG.window)
    z = jnp.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]])
    R = jnp.broadcast_to(jnp.diag(jnp.array([0.5, 0.7])), (4, 2, 2))
    new = jnp.array([True, False, True, True])
    table, lab = birth(table, jnp.int32(4), z, R, new, agent_id=2, n_agents=3, cfg=CFG)
    assert int(lab) == 7
    np.testing.assert_array_equal(table.status, [TENTATIVE] * 3)
    np.testing.assert_array_equal(table.label, [4 * 3 + 2, 5 * 3 + 2, 6 * 3 + 2])
    np.testing.assert_allclose(table.mean, [[1, 2, 0, 0], [5, 6, 0, 0], [7, 8, 0, 0]])
    np.testing.assert_allclose(table.cov[0, :2, :2], np.diag([0.5, 0.7]))
    np.testing.assert_allclose(table.cov[0, 2:, 2:], CFG.birth_vel_std**2 * np.eye(2))
    np.testing.assert_allclose(table.cov[0, :2, 2:], 0.0)
    # a fourth birth finds no free slot: nothing changes, counter does not advance
    table2, lab2 = birth(
        table, lab, z, R, jnp.array([True, False, False, False]), agent_id=2, n_agents=3, cfg=CFG
    )
    assert int(lab2) == 7
    np.testing.assert_array_equal(table2.label, table.label)


def test_record_scan_only_counted_and_window():
    table = empty_table(2, 3)
    for hit in [True, False, True, True]:
        table = record_scan(table, jnp.array([True, False]), jnp.array([hit, hit]))
    np.testing.assert_array_equal(table.history[0], [True, True, False])
    assert int(table.n_counted[0]) == 3 and int(table.n_counted[1]) == 0


@pytest.mark.jitted
def test_labels_stable_through_updates():
    target = [5.0, 5.0]
    out = _run([_scan([target])] * 6, [[0.0, 0.0]] * 6)
    labels = [int(t.label[np.argmax(np.asarray(t.status))]) for t, _ in out]
    assert len(set(labels)) == 1 and labels[0] % 3 == 1


@pytest.mark.jitted
def test_tracks_follow_moving_target_and_stay_pd():
    rng = np.random.default_rng(0)
    x = np.array([0.0, 0.0, 1.5, 0.5])
    offset = np.array([4.0, 3.0])  # camera 5 m from the target
    scans, sensors = [], []
    for _ in range(40):
        x = np.asarray(F) @ x
        R = np.asarray(noise_cov(jnp.asarray(x[:2] + offset), jnp.asarray(x[:2]), 0.1, 2.0))
        scans.append(_scan([x[:2] + rng.multivariate_normal(np.zeros(2), R)]))
        sensors.append(x[:2] + offset)
    out = _run(scans, sensors)
    for table, _ in out:
        assert np.sum(np.asarray(table.status) != EMPTY) == 1  # never a duplicate track
    table = out[-1][0]
    conf = np.asarray(table.status) == CONFIRMED
    assert conf.sum() == 1
    est = np.asarray(table.mean)[conf][0]
    assert np.linalg.norm(est[:2] - x[:2]) < 1.0
    assert np.linalg.norm(est[2:] - x[2:]) < 1.5
    assert np.all(np.linalg.eigvalsh(np.asarray(table.cov)[conf]) > 0)


def test_confirm_and_delete_rules_direct():
    t = empty_table(3, 5)
    t = t._replace(
        status=jnp.array([TENTATIVE, CONFIRMED, CONFIRMED]),
        history=jnp.array(
            [[True, False, True, False, False], [False] * 5, [False, False, False, False, True]]
        ),
        n_counted=jnp.array([3, 5, 5]),
    )
    out = confirm_and_delete(t, TrackerConfig())
    np.testing.assert_array_equal(out.status, [CONFIRMED, EMPTY, CONFIRMED])


@pytest.mark.jitted
def test_tracker_step_jitted_equals_unjitted():
    scans = [
        _scan([[5.0, 5.0], [-3.0, 2.0]]),
        _scan([[5.2, 5.1]]),
        _scan([[5.3, 5.2], [-3.1, 2.2]]),
    ]
    sensors = [[0.0, 0.0]] * 3

    def go(sc):
        return _run(sc, sensors)[-1][0]

    with jax.disable_jit():
        ref = go(scans)  # the lru-cached jit wrapper runs eagerly here
    f = _step(CFG)  # compiled: the program of the behavioural tests (same shapes), one compile
    table, lab = empty_table(CFG.max_tracks, CFG.window), jnp.int32(0)
    for s, p in zip(scans, sensors, strict=True):
        table, lab, _ = f(table, lab, s, jnp.asarray(p, jnp.float32), NO_OCC)
    for a, b in zip(jax.tree.leaves(table), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)


def _parallel_walkers(cfg):
    """Two targets walk side by side at 1.5 m/s, 3 m apart; the lower one passes 6.7 s under a
    strip. Returns per scan the labels and position traces of the confirmed tracks nearest each
    target, the hidden scans and the final table."""
    occ = make_occlusion([[0.0, 20.0, -1.0, 1.0]])
    wide = CameraParams(fov=jnp.float32(60.0), alpha=jnp.float32(0.1), r0=jnp.float32(2.0))
    step = jax.jit(
        lambda t, lab, s: tracker_step(
            t, lab, s, jnp.asarray([10.0, 0.0]), wide, occ, F, Q, agent_id=0, n_agents=1, cfg=cfg
        )
    )
    table, lab = empty_table(cfg.max_tracks, cfg.window), jnp.int32(0)
    hid_label, hid_trace, hidden = [], [], []
    for k in range(100):
        x = -5.0 + 1.5 * 0.2 * k
        under = 0.0 <= x <= 20.0
        hidden.append(under)
        table, lab, _ = step(table, lab, _scan([[x, 3.0]] + ([] if under else [[x, 0.0]])))
        conf = np.asarray(table.status) == CONFIRMED
        d = np.linalg.norm(np.asarray(table.mean)[:, :2] - np.asarray([x, 0.0]), axis=1)
        i = int(np.argmin(np.where(conf, d, np.inf)))
        ok = conf[i] and d[i] < 3.0
        cov = np.asarray(table.cov)
        hid_label.append(int(np.asarray(table.label)[i]) if ok else -1)
        hid_trace.append(float(cov[i, 0, 0] + cov[i, 1, 1]) if ok else np.nan)
    return hid_label, hid_trace, hidden, table


@pytest.mark.jitted
def test_hidden_track_coasts_beside_a_neighbour_and_is_reacquired_with_its_label():
    cfg = TrackerConfig(max_tracks=6, max_meas=4)
    labels, traces, hidden, table = _parallel_walkers(cfg)
    first = hidden.index(True)
    last = len(hidden) - 1 - hidden[::-1].index(True)
    assert labels[first - 1] >= 0
    # held under the strip (coasting: the trace grows past coast_trace) and after it, same label
    assert all(lab == labels[first - 1] for lab in labels[first - 1 :])
    assert max(traces[first : last + 1]) > cfg.coast_trace
    assert traces[-1] < 2.0
    assert int(np.sum(np.asarray(table.status) == CONFIRMED)) == 2  # no duplicate, none lost
    # plain JPDA pulls the hidden track onto the neighbour's measurements: it is lost
    plain, _, _, _ = _parallel_walkers(
        TrackerConfig(max_tracks=6, max_meas=4, priority_gating=False)
    )
    assert plain[-1] != labels[first - 1]


def test_priority_gating_keeps_coasting_tracks_off_claimed_measurements():
    from jaxmtt.tracks.tracker import priority_gating

    gated = jnp.asarray([[True, True, False], [True, False, True], [False, False, True]])
    coasting = jnp.asarray([False, True, True])
    got = np.asarray(priority_gating(gated, coasting))
    # measurement 0 is claimed by the confident track 0: coasting track 1 loses it; measurement 2
    # is gated only by coasting tracks: both keep it
    want = np.array([[True, True, False], [False, False, True], [False, False, True]])
    np.testing.assert_array_equal(got, want)


def test_expected_in_view_widens_by_sigma():
    from jaxmtt.tracks.tracker import expected_in_view

    pos = jnp.asarray([[8.0, 0.0], [8.0, 0.0], [0.0, 0.0]])
    cov = jnp.stack([jnp.eye(4) * 1.0, jnp.eye(4) * 9.0, jnp.eye(4) * 400.0])
    got = np.asarray(expected_in_view(jnp.zeros(2), pos, cov, jnp.float32(20.0), 1.0))
    # 8 + 1 <= 10, 8 + 3 > 10, 0 + 20 > 10
    np.testing.assert_array_equal(got, [True, False, False])
    plain = np.asarray(expected_in_view(jnp.zeros(2), pos, cov, jnp.float32(20.0), 0.0))
    np.testing.assert_array_equal(plain, [True, True, True])
