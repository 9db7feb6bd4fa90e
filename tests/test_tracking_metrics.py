"""`jaxmtt.metrics.tracking`: numpy GOSPA parts, label switches and fragmentations.

Every check is against an independent reference (brute force over all injections, scipy's
assignment, Stone Soup's GOSPA) or a hand-made trial whose switches are counted by hand.
"""

import itertools

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from jaxmtt.metrics.tracking import (
    assignment,
    associate_labels,
    continuity,
    gospa_parts,
    trial_metrics,
)


def _brute_min(cost):
    """Minimal total cost over all matchings of cardinality min(n, m), by enumeration."""
    n, m = cost.shape
    if n <= m:
        return min(
            sum(cost[i, j] for i, j in enumerate(p)) for p in itertools.permutations(range(m), n)
        )
    return _brute_min(cost.T)


@pytest.mark.parametrize("seed", range(12))
def test_assignment_is_optimal(seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(0, 6, size=2)
    cost = rng.integers(0, 4, size=(n, m)).astype(float) if seed % 3 == 0 else rng.random((n, m))
    col = assignment(cost)
    assert col.shape == (n,)
    used = col[col >= 0]
    assert len(set(used.tolist())) == used.size == min(n, m)  # a matching of maximal size
    if min(n, m):
        total = cost[np.flatnonzero(col >= 0), used].sum()
        np.testing.assert_allclose(total, _brute_min(cost), atol=1e-12)
        r, c = linear_sum_assignment(cost)
        np.testing.assert_allclose(total, cost[r, c].sum(), atol=1e-12)


def _brute_gospa_parts(x, y, c, p):
    """GOSPA (alpha = 2) by its assignment form: min over partial assignments, with counts."""
    n, m = len(x), len(y)
    d = cdist(x, y) if n and m else np.zeros((n, m))
    best = None
    # every set of pairs (i, j) used as localisation pairs; the rest missed/false
    for k in range(min(n, m) + 1):
        for rows in itertools.combinations(range(n), k):
            for cols in itertools.permutations(range(m), k):
                loc = sum(d[i, j] ** p for i, j in zip(rows, cols, strict=True))
                if any(d[i, j] >= c for i, j in zip(rows, cols, strict=True)):
                    continue
                val = loc + 0.5 * c**p * ((m - k) + (n - k))
                if best is None or val < best[0] - 1e-12:
                    best = (val, loc, m - k, n - k)
    return best


@pytest.mark.parametrize("seed", range(10))
def test_gospa_parts_match_brute_force_and_stonesoup_and_ospa(seed):
    rng = np.random.default_rng(100 + seed)
    n, m = rng.integers(0, 5, size=2)
    x = 25 * rng.normal(size=(n, 2))
    y = 25 * rng.normal(size=(m, 2))
    c, p = 40.0, 2.0
    got = gospa_parts(x, y, c=c, p=p)
    val, loc, missed, false = _brute_gospa_parts(x, y, c, p)
    np.testing.assert_allclose(got.gospa, val ** (1 / p), rtol=1e-9)
    np.testing.assert_allclose(
        got.gospa**p, got.localisation**p + c**p / 2 * (got.missed + got.false)
    )
    np.testing.assert_allclose(got.localisation**p, loc, rtol=1e-9, atol=1e-9)
    assert (got.missed, got.false) == (missed, false)
    # OSPA from the same assignment = the definition (scipy)
    big = max(n, m)
    if big == 0:
        assert got.ospa == 0.0
    else:
        a = 0.0
        if n and m:
            cost = np.minimum(cdist(x, y), c) ** p
            r, cc = linear_sum_assignment(cost)
            a = cost[r, cc].sum()
        np.testing.assert_allclose(got.ospa, ((a + c**p * abs(n - m)) / big) ** (1 / p), rtol=1e-9)


def test_gospa_parts_match_stonesoup():
    from datetime import datetime

    from stonesoup.measures import Euclidean
    from stonesoup.metricgenerator.ospametric import GOSPAMetric
    from stonesoup.types.state import State

    rng = np.random.default_rng(7)
    x, y = 30 * rng.normal(size=(4, 2)), 30 * rng.normal(size=(3, 2))
    now = datetime(2021, 1, 1)
    metric = GOSPAMetric(c=40.0, p=2.0, measure=Euclidean())
    val = metric.compute_gospa_metric(
        [State(v.reshape(2, 1), timestamp=now) for v in x],
        [State(v.reshape(2, 1), timestamp=now) for v in y],
    )[0].value
    got = gospa_parts(x, y, c=40.0, p=2.0)
    np.testing.assert_allclose(got.gospa, val["distance"], rtol=1e-9)
    np.testing.assert_allclose(got.localisation**2, val["localisation"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(40.0**2 / 2 * got.missed, val["missed"], rtol=1e-9)
    np.testing.assert_allclose(40.0**2 / 2 * got.false, val["false"], rtol=1e-9)


def test_continuity_counts_by_hand():
    # target 0: 5, 5, -, 5, 7, 7, 5  -> switches 2 (5->7, 7->5), one gap -> 1 fragmentation
    # target 1: -, 3, 3, 3, -, -, -  -> no switch, no fragmentation (lost for good at the end)
    labels = np.array([[5, -1], [5, 3], [-1, 3], [5, 3], [7, -1], [7, -1], [5, -1]])
    sw, fr = continuity(labels)
    assert sw.tolist() == [2, 0] and fr.tolist() == [1, 0]


def _hand_made_trial():
    """Two targets on parallel lines, one agent, 8 epochs of 1 step, 3 track slots.

    Target 0 (y = 0) is held by label 10, then by label 11 from epoch 3 (a switch), lost at
    epoch 5 and re-acquired at epoch 6 by label 11 (a fragmentation, no switch). At epoch 4 a
    false track sits 3 m from target 1, which is held by label 20 (3.5 m away would lose against
    it in a plain nearest assignment, but MOTA keeps 20 while it stays in the gate). Target 1
    is always held by label 20: no switch, no fragmentation.
    """
    E, T = 8, 3
    x = 10.0 * np.arange(E + 1)
    truth = np.zeros((E + 1, 2, 2))
    truth[:, 0, 0] = x
    truth[:, 1, 0] = x
    truth[:, 1, 1] = 100.0
    mean = np.zeros((E, 1, T, 4))
    status = np.zeros((E, 1, T), int)
    label = np.full((E, 1, T), -1)
    for e in range(E):
        t0 = truth[e + 1, 0]
        t1 = truth[e + 1, 1]
        # slot 0: the track of target 0 (absent at epoch 5)
        if e != 5:
            mean[e, 0, 0, :2] = t0 + [1.0, 0.5]
            status[e, 0, 0] = 2
            label[e, 0, 0] = 10 if e < 3 else 11
        # slot 1: target 1's track, 3.5 m off
        mean[e, 0, 1, :2] = t1 + [0.0, 3.5]
        status[e, 0, 1] = 2
        label[e, 0, 1] = 20
        if e == 4:  # slot 2: a false track 3 m from target 1
            mean[e, 0, 2, :2] = t1 + [3.0, 0.0]
            status[e, 0, 2] = 2
            label[e, 0, 2] = 30
        else:  # a tentative track far away: never counted
            mean[e, 0, 2, :2] = [500.0, 500.0]
            status[e, 0, 2] = 1
            label[e, 0, 2] = 31
    arrays = {
        "truth_pos": truth,
        "truth_exists": np.ones((E + 1, 2), bool),
        "tracks_mean": mean,
        "tracks_status": status,
        "tracks_label": label,
    }
    return arrays


def test_trial_metrics_on_a_hand_made_trial():
    arrays = _hand_made_trial()
    m = trial_metrics(arrays, steps_per_epoch=1, c=40.0, p=2.0, gate=10.0)
    assert m.switches.tolist() == [[1, 0]]
    assert m.fragmentations.tolist() == [[1, 0]]
    # GOSPA parts per epoch: epoch 5 misses target 0, epoch 4 has one false track
    assert m.missed[:, 0].tolist() == [0, 0, 0, 0, 0, 1, 0, 0]
    assert m.false[:, 0].tolist() == [0, 0, 0, 0, 1, 0, 0, 0]
    loc2 = 1.0**2 + 0.5**2 + 3.5**2
    np.testing.assert_allclose(m.localisation[0, 0] ** 2, loc2)
    # epoch 4: GOSPA pairs target 1 with the nearer false track (3 m), the 3.5 m one is false
    np.testing.assert_allclose(m.gospa[4, 0] ** 2, 1.0**2 + 0.5**2 + 3.0**2 + 40.0**2 / 2)
    np.testing.assert_allclose(m.gospa[5, 0] ** 2, 3.5**2 + 40.0**2 / 2)
    # OSPA at epoch 5: one of two targets missed
    np.testing.assert_allclose(m.ospa[5, 0] ** 2, (3.5**2 + 40.0**2) / 2)


def test_association_keeps_the_previous_label_within_the_gate():
    # a plain nearest-neighbour assignment would give target 1 the false track (3 m < 3.5 m)
    arrays = _hand_made_trial()
    pos = arrays["tracks_mean"][:, 0, :, :2]
    ok = arrays["tracks_status"][:, 0] == 2
    lab = arrays["tracks_label"][:, 0]
    labels = associate_labels(pos, ok, lab, arrays["truth_pos"][1:], np.ones((8, 2), bool))
    assert labels[:, 1].tolist() == [20] * 8
    assert labels[:, 0].tolist() == [10, 10, 10, 11, 11, -1, 11, 11]
