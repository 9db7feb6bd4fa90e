"""Tests for OSPA / GOSPA against an independent scipy reference and against Stone Soup.

The assignment inside OSPA is an auction whose ``lax.while_loop``s run op by op under
``jax.disable_jit()``; so the unjitted tests use a few sets of capacity 4 and the sweeps run the
compiled, vmapped metric (marked ``jitted``), still compared with the reference.
"""

from __future__ import annotations

import datetime

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from jaxmtt.metrics.ospa import gospa, ospa, ospa_components
from jaxmtt.utils.assignment import final_epsilon


def _reference_ospa(x: np.ndarray, y: np.ndarray, c: float, p: float):
    """(total, localisation, cardinality) by the definition of Schuhmacher et al. (2008)."""
    n, m = len(x), len(y)
    if n == 0 and m == 0:
        return 0.0, 0.0, 0.0
    if n == 0 or m == 0:
        return c, 0.0, c
    cost = np.minimum(cdist(x, y), c) ** p  # d^(c)(x, y)^p, rectangular
    rows, cols = linear_sum_assignment(cost)  # the smaller set is fully assigned
    big, small = max(n, m), min(n, m)
    loc_p = cost[rows, cols].sum() / big
    card_p = c**p * (big - small) / big
    return (loc_p + card_p) ** (1 / p), loc_p ** (1 / p), card_p ** (1 / p)


def _reference_gospa(x: np.ndarray, y: np.ndarray, c: float, p: float, alpha: float) -> float:
    """GOSPA by the definition of Rahmathullah et al. (2017)."""
    n, m = len(x), len(y)
    assigned = 0.0
    if n and m:
        cost = np.minimum(cdist(x, y), c) ** p
        rows, cols = linear_sum_assignment(cost)
        assigned = cost[rows, cols].sum()
    return (assigned + c**p / alpha * abs(n - m)) ** (1 / p)


def _pad(points: np.ndarray, capacity: int, dim: int = 2, fill: float = 1e3):
    """Pad a [k, d] point array to capacity rows (padding far away, to catch mask bugs)."""
    out = np.full((capacity, dim), fill)
    out[: len(points)] = points
    return out, np.arange(capacity) < len(points)


def _random_sets(rng: np.random.Generator, batch: int, cap_x: int, cap_y: int, scale: float):
    xs, ys = [], []
    for _ in range(batch):
        n = rng.integers(0, cap_x + 1)
        m = rng.integers(0, cap_y + 1)
        centre = scale * rng.normal(size=2)
        xs.append(centre + scale * rng.normal(size=(n, 2)))
        ys.append(centre + scale * rng.normal(size=(m, 2)))
    return xs, ys


def _stack(sets, capacity):
    padded = [_pad(s, capacity) for s in sets]
    return np.stack([p[0] for p in padded]), np.stack([p[1] for p in padded])


# --------------------------------------------------------------------------------- unjitted


@pytest.mark.parametrize(("n", "m", "seed"), [(3, 2, 0), (0, 2, 1), (4, 4, 2), (1, 3, 3)])
def test_matches_reference_unjitted(n, m, seed):
    rng = np.random.default_rng(seed)
    x = 30.0 * rng.normal(size=(n, 2))
    y = 30.0 * rng.normal(size=(m, 2))
    xp, xv = _pad(x, 4)
    yp, yv = _pad(y, 4)
    got = ospa_components(jnp.asarray(xp, jnp.float32), xv, jnp.asarray(yp, jnp.float32), yv)
    want = _reference_ospa(x, y, 40.0, 2.0)
    np.testing.assert_allclose(np.array(got), want, rtol=1e-4, atol=1e-4)


def test_empty_conventions():
    pts = jnp.asarray(np.arange(8.0).reshape(4, 2))
    none = jnp.zeros(4, bool)
    some = jnp.array([True, True, False, True])
    np.testing.assert_array_equal(np.array(ospa_components(pts, none, pts, none)), [0, 0, 0])
    np.testing.assert_allclose(np.array(ospa_components(pts, some, pts, none, c=7.0)), [7, 0, 7])
    np.testing.assert_allclose(np.array(ospa_components(pts, none, pts, some, c=7.0)), [7, 0, 7])
    assert float(gospa(pts, none, pts, none)) == 0.0
    # three unmatched points: (3 c^p / alpha)^(1/p)
    np.testing.assert_allclose(float(gospa(pts, some, pts, none, c=7.0, p=1.0)), 3 * 7.0 / 2)
    # zero-capacity arrays
    empty = jnp.zeros((0, 2))
    assert float(ospa(empty, jnp.zeros(0, bool), empty, jnp.zeros(0, bool))) == 0.0
    np.testing.assert_allclose(float(ospa(pts, some, empty, jnp.zeros(0, bool), c=3.0)), 3.0)


def test_identical_sets_and_cutoff():
    pts = jnp.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [5.0, 5.0]])
    valid = jnp.ones(4, bool)
    assert float(ospa(pts, valid, pts[::-1], valid)) == pytest.approx(0.0, abs=1e-6)
    far = pts + 1e4  # every pair beyond the cut-off: OSPA = c
    assert float(ospa(pts, valid, far, valid, c=40.0)) == pytest.approx(40.0)


def test_gradient_is_finite():
    """Gradients flow through the matched distances (not the assignment) and stay finite."""
    x = jnp.array([[0.0, 0.0], [3.0, 4.0], [1.0, 1.0], [0.0, 0.0]])
    y = jnp.array([[0.0, 0.0], [3.0, 1.0], [9.0, 9.0], [0.0, 0.0]])
    xv = jnp.array([True, True, True, False])
    yv = jnp.array([True, True, False, False])
    grad = jax.grad(lambda x: ospa(x, xv, y, yv, c=5.0, p=2.0))(x)
    assert np.all(np.isfinite(np.asarray(grad)))
    assert np.allclose(np.asarray(grad)[3], 0.0)  # padding row
    assert np.abs(np.asarray(grad)[2]).sum() > 0  # x_2 is matched to y_1 at distance 2


def test_validation():
    pts = jnp.zeros((2, 2))
    valid = jnp.ones(2, bool)
    for kwargs, name in [
        ({"c": 0.0}, "c"),
        ({"c": -1.0}, "c"),
        ({"c": float("inf")}, "c"),
        ({"p": 0.5}, "p"),
        ({"p": float("inf")}, "p"),
    ]:
        with pytest.raises(ValueError, match=rf"^{name} "):
            ospa(pts, valid, pts, valid, **kwargs)
    for alpha in (0.0, 2.5):
        with pytest.raises(ValueError, match="alpha"):
            gospa(pts, valid, pts, valid, alpha=alpha)
    with pytest.raises(ValueError, match="point arrays"):
        ospa(pts, valid, jnp.zeros((2, 3)), valid)


# ------------------------------------------------------------------------- compiled sweeps


def _batched_metrics(c: float, p: float):
    def one(x, xv, y, yv):
        total, loc, card = ospa_components(x, xv, y, yv, c=c, p=p)
        g2 = gospa(x, xv, y, yv, c=c, p=p, alpha=2.0)
        g1 = gospa(x, xv, y, yv, c=c, p=p, alpha=1.0)
        return jnp.stack([total, loc, card, g2, g1])

    return jax.jit(jax.vmap(one))


@pytest.mark.jitted
@pytest.mark.parametrize(
    ("c", "p", "scale", "use_x64"),
    [
        (40.0, 2.0, 30.0, True),
        (5.0, 1.0, 3.0, True),
        (3.0, 3.0, 2.0, True),
        (40.0, 2.0, 30.0, False),
    ],
)
def test_matches_reference_sweep(c, p, scale, use_x64):
    """150 random set pairs of random, unequal cardinalities 0..5 and 0..7 (empty included)."""
    rng = np.random.default_rng(int(10 * c + p))
    xs, ys = _random_sets(rng, 150, 5, 7, scale)
    xp, xv = _stack(xs, 5)
    yp, yv = _stack(ys, 7)
    with jax.enable_x64(use_x64):
        dtype = jnp.float64 if use_x64 else jnp.float32
        got = np.asarray(
            _batched_metrics(c, p)(jnp.asarray(xp, dtype), xv, jnp.asarray(yp, dtype), yv)
        )
    rtol = 1e-6 if use_x64 else 1e-4
    for b, (x, y) in enumerate(zip(xs, ys, strict=True)):
        want = _reference_ospa(x, y, c, p)
        np.testing.assert_allclose(got[b, :3], want, rtol=rtol, atol=rtol * c)
        np.testing.assert_allclose(got[b, 3], _reference_gospa(x, y, c, p, 2.0), rtol=rtol)
        np.testing.assert_allclose(got[b, 4], _reference_gospa(x, y, c, p, 1.0), rtol=rtol)
        # total^p = loc^p + card^p
        np.testing.assert_allclose(got[b, 0] ** p, got[b, 1] ** p + got[b, 2] ** p, rtol=10 * rtol)
    assert np.all((got[:, 0] >= 0) & (got[:, 0] <= c * (1 + rtol)))
    assert (xv.sum(1) == 0).any() and (yv.sum(1) == 0).any()


def _stonesoup_states(points, cls):
    from stonesoup.types.array import StateVector

    t0 = datetime.datetime(2024, 1, 1)
    # 4-D states (x, vx, y, vy); the measure looks at the position dims (0, 2) only.
    return [cls(StateVector([q[0], 1.0, q[1], -1.0]), timestamp=t0) for q in points]


@pytest.mark.jitted
@pytest.mark.parametrize("p", [1.0, 2.0])
def test_matches_stonesoup(p, x64):
    from stonesoup.measures import Euclidean
    from stonesoup.metricgenerator.ospametric import GOSPAMetric, OSPAMetric
    from stonesoup.types.groundtruth import GroundTruthState
    from stonesoup.types.state import State

    c = 10.0
    measure = Euclidean(mapping=(0, 2))
    ospa_metric = OSPAMetric(c=c, p=p, measure=measure)
    gospa_metric = GOSPAMetric(c=c, p=p, measure=measure)
    rng = np.random.default_rng(5)
    xs, ys = _random_sets(rng, 40, 5, 5, 6.0)
    keep = [i for i, (x, y) in enumerate(zip(xs, ys, strict=True)) if len(x) + len(y) > 0]
    xs = [xs[i] for i in keep]  # Stone Soup needs a timestamp, hence a state
    ys = [ys[i] for i in keep]
    xp, xv = _stack(xs, 5)
    yp, yv = _stack(ys, 5)
    got = np.asarray(_batched_metrics(c, p)(xp, xv, yp, yv))
    for b, (x, y) in enumerate(zip(xs, ys, strict=True)):
        tracks = _stonesoup_states(x, State)
        truths = _stonesoup_states(y, GroundTruthState)
        ss_ospa = ospa_metric.compute_OSPA_distance(tracks, truths).value
        ss_gospa = gospa_metric.compute_gospa_metric(tracks, truths)[0].value["distance"]
        np.testing.assert_allclose(got[b, 3], ss_gospa, rtol=1e-9, atol=1e-9)
        if p == 1.0:
            np.testing.assert_allclose(got[b, 0], ss_ospa, rtol=1e-9, atol=1e-9)
        else:
            # Stone Soup 1.9's OSPA solves the assignment on min(d, c) and only then raises the
            # matched distances to the power p: for p != 1 that pairing can be suboptimal, so its
            # value is an upper bound, equal to ours whenever the two pairings agree.
            assert got[b, 0] <= ss_ospa + 1e-9
            if abs(_stonesoup_recipe(x, y, c, p) - _reference_ospa(x, y, c, p)[0]) < 1e-12:
                np.testing.assert_allclose(got[b, 0], ss_ospa, rtol=1e-9, atol=1e-9)


def _stonesoup_recipe(x, y, c, p):
    """Stone Soup's OSPA recipe: assign on min(d, c), then average the p-th powers."""
    n, m = len(x), len(y)
    if n == 0 or m == 0:
        return c
    cost = np.full((max(n, m), max(n, m)), c)
    cost[:n, :m] = np.minimum(cdist(x, y), c)
    rows, cols = linear_sum_assignment(cost)
    return (np.sum(cost[rows, cols] ** p) / max(n, m)) ** (1 / p)


# A single compiled function for the property test (one compile for all examples).
_CAP = 4
_pairwise_ospa = jax.jit(jax.vmap(lambda x, xv, y, yv: ospa(x, xv, y, yv, c=20.0, p=2.0)))

_point = st.tuples(
    st.floats(-40, 40, allow_nan=False, width=32), st.floats(-40, 40, allow_nan=False, width=32)
)
_point_set = st.lists(_point, min_size=0, max_size=_CAP)


@pytest.mark.jitted
@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(a=_point_set, b=_point_set, z=_point_set)
def test_metric_properties(a, b, z, x64):
    """Symmetry, identity, bounds and the triangle inequality (OSPA is a metric)."""
    sets = [_pad(np.array(s, dtype=float).reshape(-1, 2), _CAP) for s in (a, b, z)]
    pairs = [(0, 1), (1, 0), (1, 2), (0, 2), (0, 0)]
    x = np.stack([sets[i][0] for i, _ in pairs])
    xv = np.stack([sets[i][1] for i, _ in pairs])
    y = np.stack([sets[j][0] for _, j in pairs])
    yv = np.stack([sets[j][1] for _, j in pairs])
    d_ab, d_ba, d_bz, d_az, d_aa = np.asarray(_pairwise_ospa(x, xv, y, yv))
    # The auction's documented tolerance: K * eps_final * c^p on the p-th power, i.e. at most
    # (K eps_final)^(1/p) c on OSPA itself (near-coincident points may be paired either way).
    tol = (_CAP * final_epsilon(_CAP, jnp.float64)) ** 0.5 * 20.0 + 1e-9
    assert d_ab == pytest.approx(d_ba, abs=tol)
    assert d_aa == pytest.approx(0.0, abs=tol)
    assert 0.0 <= d_ab <= 20.0 + tol
    assert d_az <= d_ab + d_bz + tol


@pytest.mark.jitted
def test_jitted_vmap_matches_unjitted():
    rng = np.random.default_rng(9)
    xs, ys = _random_sets(rng, 3, 4, 4, 20.0)
    xp, xv = _stack(xs, 4)
    yp, yv = _stack(ys, 4)
    xp = jnp.asarray(xp, jnp.float32)
    yp = jnp.asarray(yp, jnp.float32)
    jitted = np.asarray(jax.jit(jax.vmap(ospa))(xp, xv, yp, yv))
    with jax.disable_jit():
        # vmap of the eager while_loops is very slow: compare item by item.
        eager = np.array([float(ospa(xp[b], xv[b], yp[b], yv[b])) for b in range(3)])
    np.testing.assert_allclose(jitted, eager, rtol=1e-6, atol=1e-6)
