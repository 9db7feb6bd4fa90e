"""Tests of the ground-truth models (jaxmtt.world.truth)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import jaxmtt.world.truth as truth_mod
from jaxmtt.config import MapConfig, RouteConfig, TruthConfig
from jaxmtt.types import Truth
from jaxmtt.world.truth import (
    generate_truth,
    levy_truth,
    pad_routes,
    read_replay_csv,
    replay_truth,
    route_truth,
    trial_truth_key,
    truncated_pareto,
)

# The paper's four pedestrians crossing the parking lot (start -> end).
PARKING = np.array(
    [
        [[27.0, 1.0], [51.0, 66.0]],
        [[42.0, 7.0], [-24.0, -11.0]],
        [[23.0, 32.0], [91.0, 51.0]],
        [[10.0, 56.0], [76.0, 35.0]],
    ]
)
DT = 0.2
ARRIVE = 1.0  # route_truth's default arrive_radius (m)
LEVY = dict(levy_exponent=1.5, levy_min_step=2.0, levy_max_step=60.0)
X_RANGE, Y_RANGE = (-30.0, 100.0), (-20.0, 70.0)

# Compiled once per session and shared by the jitted tests (op-by-op execution under
# jax.disable_jit compiles every primitive separately, so most generation tests are jitted).
_route20 = jax.jit(lambda k: route_truth(k, PARKING, 20, DT))
_levy20 = jax.jit(lambda k: levy_truth(k, 4, 20, DT, x_range=X_RANGE, y_range=Y_RANGE))


def _trunc_pareto_cdf(x, a=1.5, lo=2.0, hi=60.0):
    x = np.clip(x, lo, hi)
    return (1.0 - (lo / x) ** a) / (1.0 - (lo / hi) ** a)


def _turn_angles(vel):
    """Angle (rad) between consecutive velocities along axis -3 ([..., S, K, 2]); nan if stopped."""
    v0, v1 = vel[..., :-1, :, :], vel[..., 1:, :, :]
    cross = v0[..., 0] * v1[..., 1] - v0[..., 1] * v1[..., 0]
    ang = np.abs(np.arctan2(cross, np.sum(v0 * v1, axis=-1)))
    moving = (np.linalg.norm(v0, axis=-1) > 0) & (np.linalg.norm(v1, axis=-1) > 0)
    return np.where(moving, ang, np.nan)


# --------------------------------------------------------------------------------------------
# Flight lengths
# --------------------------------------------------------------------------------------------


def test_truncated_pareto_matches_law():
    x = np.asarray(truncated_pareto(jax.random.PRNGKey(0), (20000,), **_pareto_kw()), float)
    assert x.min() >= 2.0 and x.max() < 60.0
    assert stats.kstest(x, _trunc_pareto_cdf).pvalue > 0.01
    # Tail fraction beyond 20 m within 4 Monte Carlo standard errors.
    p = 1.0 - _trunc_pareto_cdf(20.0)
    se = np.sqrt(p * (1 - p) / x.size)
    assert abs(np.mean(x > 20.0) - p) < 4 * se


def _pareto_kw():
    return dict(exponent=1.5, x_min=2.0, x_max=60.0)


def test_truncated_pareto_untruncated_and_validation():
    x = np.asarray(truncated_pareto(jax.random.PRNGKey(1), (5000,), x_max=float("inf")))
    assert x.min() >= 2.0 and np.isfinite(x).all()
    with pytest.raises(ValueError, match="levy_exponent"):
        truncated_pareto(jax.random.PRNGKey(0), (3,), exponent=0.0)
    with pytest.raises(ValueError, match="levy_max_step"):
        truncated_pareto(jax.random.PRNGKey(0), (3,), x_min=5.0, x_max=4.0)


# --------------------------------------------------------------------------------------------
# Routed walkers
# --------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_route_deterministic_and_key_dependent():
    a = _route20(jax.random.PRNGKey(0))
    b = _route20(jax.random.PRNGKey(0))
    c = _route20(jax.random.PRNGKey(1))
    assert isinstance(a, Truth)
    assert a.pos.shape == (21, 4, 2) and a.vel.shape == (21, 4, 2) and a.exists.shape == (21, 4)
    assert bool(jnp.all(a.exists))
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.vel, b.vel)
    assert np.all(np.abs(np.asarray(a.pos[-1] - c.pos[-1])).max(axis=-1) > 1e-3)
    np.testing.assert_allclose(a.pos[0], PARKING[:, 0], atol=1e-6)


@pytest.mark.jitted
def test_route_velocity_is_position_difference():
    tr = _route20(jax.random.PRNGKey(2))
    np.testing.assert_allclose(tr.pos[1:] - tr.pos[:-1], tr.vel[:-1] * DT, atol=2e-5)
    speed = np.linalg.norm(np.asarray(tr.vel), axis=-1)
    assert np.all((speed >= 1.0 - 1e-4) & (speed <= 3.0 + 1e-4))


@pytest.mark.jitted
def test_route_without_bend_is_straight():
    w = np.array([[[0.0, 0.0], [30.0, 10.0]]])
    tr = jax.jit(lambda k: route_truth(k, w, 25, DT, bend=0.0))(jax.random.PRNGKey(3))
    u = (w[0, 1] - w[0, 0]) / np.linalg.norm(w[0, 1] - w[0, 0])
    rel = np.asarray(tr.pos[:, 0]) - w[0, 0]
    np.testing.assert_allclose(rel[:, 0] * u[1] - rel[:, 1] * u[0], 0.0, atol=1e-4)


@pytest.mark.jitted
def test_parking_routes_over_50_keys():
    # 50 trials with their own truth, drawn in one vmapped call through the config adapter.
    cfg = _route_cfg(per_trial=True)
    keys = jax.vmap(lambda t: trial_truth_key(2021, t, cfg.truth_seed, cfg.per_trial))(
        jnp.arange(50)
    )
    many = jax.jit(jax.vmap(lambda k: generate_truth(k, cfg, MAP, 600, DT)))(keys)  # 120 s
    pos, vel = np.asarray(many.pos, float), np.asarray(many.vel, float)
    assert pos.shape == (50, 601, 4, 2) and bool(jnp.all(many.exists))
    # Everyone arrives within 120 s and then stands still at (within 1 m of) the end point.
    d_end = np.linalg.norm(pos - PARKING[:, 1], axis=-1)
    assert np.all(d_end[:, -1] <= ARRIVE + 1e-4)
    speed = np.linalg.norm(vel, axis=-1)
    assert np.all(speed[:, -1] == 0.0)
    n_moving = np.sum(speed > 0, axis=1)  # moving steps are a prefix
    moving_prefix = np.arange(601)[None, :, None] < n_moving[:, None, :]
    np.testing.assert_array_equal(speed > 0, moving_prefix)
    # Speeds within [1, 3] m/s while moving, except the shortened arrival step (<= 3 m/s).
    last = n_moving[:, None, :] - 1
    cruising = moving_prefix & (np.arange(601)[None, :, None] < last)
    assert np.all(speed[cruising] >= 1.0 - 1e-4) and np.all(speed[cruising] <= 3.0 + 1e-4)
    assert np.all(speed <= 3.0 + 1e-4)
    # Velocities are the position differences.
    np.testing.assert_allclose(pos[:, 1:] - pos[:, :-1], vel[:, :-1] * DT, atol=5e-5)
    # Smooth: heading changes per 0.2 s step well below 60 degrees (about 23 measured).
    assert np.nanmax(_turn_angles(vel)) < np.radians(45.0)
    # Bent but within a corridor around the straight line.
    a, b = PARKING[:, 0], PARKING[:, 1]
    u = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
    rel = pos - a
    lateral = np.abs(rel[..., 0] * u[:, 1] - rel[..., 1] * u[:, 0]).max(axis=1)  # [50, 4]
    assert np.mean(lateral) > 2.0 and np.all(lateral > 0.05)
    assert np.all(lateral < 35.0)
    along = rel[..., 0] * u[:, 0] + rel[..., 1] * u[:, 1]
    assert np.all(along > -20.0) and np.all(along < np.linalg.norm(b - a, axis=-1) + 20.0)
    path = np.sum(np.linalg.norm(np.diff(pos, axis=1), axis=-1), axis=1)
    assert np.mean(path / np.linalg.norm(b - a, axis=-1)) > 1.01
    # Over the paper's 40 s (200 steps) the walkers are on their way, mostly not yet arrived.
    assert 0.1 < np.mean(d_end[:, 200] > ARRIVE) < 0.9


@pytest.mark.jitted
def test_route_intermediate_waypoints_and_padding():
    routes = [
        [[0.0, 0.0], [30.0, 0.0], [0.0, 1.0]],  # out and back
        [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0], [0.0, 0.5]],  # tight square at 3 m
        [[5.0, 5.0], [5.0, 5.0]],  # standing target
        [[0.0, 0.0], [20.0, 0.0]],
    ]
    w = pad_routes(routes)
    assert w.shape == (4, 5, 2)
    np.testing.assert_array_equal(w[0, 2:], [[0.0, 1.0]] * 3)
    keys = jax.random.split(jax.random.PRNGKey(5), 20)
    f = jax.jit(jax.vmap(lambda k: route_truth(k, w, 300, DT, speed_range=(3.0, 3.0))))
    tr = f(keys)
    pos = np.asarray(tr.pos, float)
    assert np.nanmax(_turn_angles(np.asarray(tr.vel, float))) < np.radians(60.0)
    for r, route in enumerate(routes):
        for key_i in range(len(keys)):
            p = pos[key_i, :, r]
            assert np.linalg.norm(p[-1] - route[-1]) <= ARRIVE + 1e-4
            # Waypoints visited in order (within the arrive radius plus one step's length).
            s = 0
            for q in route[1:-1]:
                d = np.linalg.norm(p[s:] - np.asarray(q), axis=-1)
                hit = np.nonzero(d <= ARRIVE + 3.0 * DT)[0]
                assert hit.size, (r, key_i, q)
                s += int(hit[0])
    np.testing.assert_array_equal(pos[:, :, 2], np.broadcast_to([5.0, 5.0], pos[:, :, 2].shape))


def test_route_validation():
    k = jax.random.PRNGKey(0)
    with pytest.raises(ValueError, match="speed_range"):
        route_truth(k, PARKING, 5, DT, speed_range=(0.0, 3.0))
    with pytest.raises(ValueError, match="speed_range"):
        route_truth(k, PARKING, 5, DT, speed_range=(3.0, 1.0))
    with pytest.raises(ValueError, match="dt"):
        route_truth(k, PARKING, 5, 0.0)
    with pytest.raises(ValueError, match="n_steps"):
        route_truth(k, PARKING, -1, DT)
    with pytest.raises(ValueError, match="bend"):
        route_truth(k, PARKING, 5, DT, bend=-0.1)
    with pytest.raises(ValueError, match="levy_min_step"):
        route_truth(k, PARKING, 5, DT, levy_min_step=0.0)
    with pytest.raises(ValueError, match="waypoints"):
        route_truth(k, PARKING[:, :1], 5, DT)
    with pytest.raises(ValueError, match=r"routes\[1\]"):
        pad_routes([[[0, 0], [1, 1]], [[0, 0]]])


@pytest.mark.jitted
def test_route_float64(x64):
    tr = jax.jit(lambda k: route_truth(k, PARKING, 10, DT))(jax.random.PRNGKey(0))
    assert tr.pos.dtype == jnp.float64 and tr.vel.dtype == jnp.float64
    assert bool(jnp.all(jnp.isfinite(tr.pos)))


@pytest.mark.jitted
def test_jitted_equals_unjitted():
    key = jax.random.PRNGKey(11)

    def both(k):  # small shapes: the un-jitted run compiles every primitive separately
        r = route_truth(k, PARKING[:2], 12, DT)
        lv = levy_truth(k, 2, 12, DT, x_range=(0.0, 5.0), y_range=(0.0, 3.0))
        return r, lv

    jitted = jax.jit(both)(key)
    with jax.disable_jit():
        plain = both(key)
    for a, b in zip(jitted, plain, strict=True):
        np.testing.assert_allclose(a.pos, b.pos, atol=1e-4)
        np.testing.assert_allclose(a.vel, b.vel, atol=1e-3)
        np.testing.assert_array_equal(a.exists, b.exists)


# --------------------------------------------------------------------------------------------
# Free Levy walkers
# --------------------------------------------------------------------------------------------


@pytest.mark.jitted
def test_levy_deterministic_shapes():
    kw = dict(x_range=(0.0, 50.0), y_range=(-10.0, 10.0))
    a = _levy20(jax.random.PRNGKey(0))
    b = _levy20(jax.random.PRNGKey(0))
    c = _levy20(jax.random.PRNGKey(1))
    assert a.pos.shape == (21, 4, 2) and bool(jnp.all(a.exists))
    np.testing.assert_array_equal(a.pos, b.pos)
    assert not np.allclose(a.pos, c.pos)
    with pytest.raises(ValueError, match="n_targets"):
        levy_truth(jax.random.PRNGKey(0), 0, 5, DT, **kw)
    with pytest.raises(ValueError, match="x_range"):
        levy_truth(jax.random.PRNGKey(0), 2, 5, DT, x_range=(1.0, 1.0), y_range=(0.0, 1.0))


@pytest.mark.jitted
def test_levy_reflects_inside_map_with_speeds_in_range():
    x_range, y_range = (-5.0, 25.0), (0.0, 15.0)
    f = jax.jit(
        jax.vmap(lambda k: levy_truth(k, 5, 500, DT, x_range=x_range, y_range=y_range, **LEVY))
    )
    tr = f(jax.random.split(jax.random.PRNGKey(7), 20))
    pos, vel = np.asarray(tr.pos, float), np.asarray(tr.vel, float)
    assert np.all(pos[..., 0] >= x_range[0]) and np.all(pos[..., 0] <= x_range[1])
    assert np.all(pos[..., 1] >= y_range[0]) and np.all(pos[..., 1] <= y_range[1])
    speed = np.linalg.norm(vel, axis=-1)
    assert np.all(speed >= 1.0 - 1e-4) and np.all(speed <= 3.0 + 1e-4)
    # Reflections happened (the walkers hit the borders) ...
    near = (pos[..., 0] < x_range[0] + 0.6) | (pos[..., 0] > x_range[1] - 0.6)
    assert near.sum() > 100
    # ... and wherever the velocity does not change, it is the position difference.
    same = np.all(np.abs(vel[:, 1:] - vel[:, :-1]) < 1e-5, axis=-1)
    diff = pos[:, 1:] - pos[:, :-1]
    err = np.linalg.norm(diff - vel[:, :-1] * DT, axis=-1)
    assert same.mean() > 0.8
    assert np.all(err[same] < 1e-4)
    assert np.all(np.linalg.norm(diff, axis=-1) <= 3.0 * DT + 1e-4)


@pytest.mark.jitted
def test_levy_walked_flight_lengths_follow_truncated_pareto(x64):
    # A huge map (no reflection); corners reconstructed from the trajectory in float64.
    f = jax.jit(
        jax.vmap(lambda k: levy_truth(k, 10, 500, DT, x_range=(-1e4, 1e4), y_range=(-1e4, 1e4)))
    )
    tr = f(jax.random.split(jax.random.PRNGKey(42), 20))
    pos = np.asarray(tr.pos).transpose(0, 2, 1, 3).reshape(-1, 501, 2)
    vel = np.asarray(tr.vel).transpose(0, 2, 1, 3).reshape(-1, 501, 2)
    lengths = []
    for p, v in zip(pos, vel, strict=True):
        if np.any(np.abs(p) > 1e4 - 1.0):  # a walker that started at the border may reflect
            continue
        change = np.nonzero(np.linalg.norm(v[1:] - v[:-1], axis=-1) > 1e-9)[0]
        corners = [p[0]]
        # A corner c inside step s: c = p[s] + tau v_old and p[s+1] = c + (dt - tau) v_new.
        for s in change:
            w = v[s] - v[s + 1]
            tau = np.dot(p[s + 1] - p[s] - DT * v[s + 1], w) / np.dot(w, w)
            assert -1e-6 <= tau <= DT + 1e-6
            corners.append(p[s] + tau * v[s])
        lengths.extend(np.linalg.norm(np.diff(np.asarray(corners), axis=0), axis=-1))
    lengths = np.asarray(lengths)  # the last (censored) flight of each walker is excluded
    assert lengths.size > 3000
    assert lengths.min() > 2.0 - 1e-6 and lengths.max() < 60.0 + 1e-6
    assert stats.kstest(lengths, _trunc_pareto_cdf).pvalue > 0.01


# --------------------------------------------------------------------------------------------
# Replay
# --------------------------------------------------------------------------------------------


def _write(tmp_path, text, name="truth.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_replay_reproduces_and_interpolates(tmp_path):
    text = (
        "t,target,x,y\n"
        "0.0,7,0.0,0.0\n"
        "1.0,7,2.0,4.0\n"
        "2.0,7,2.0,8.0\n"
        "0.6,3,10.0,10.0\n"
        "1.5,3,10.0,13.0\n"  # off the 0.2 s grid
        "\n"
        "1.2,3,10.0,12.0\n"  # rows out of order
    )
    path = _write(tmp_path, text)
    data = read_replay_csv(path)
    assert list(data) == [3, 7]
    np.testing.assert_array_equal(data[3][:, 0], [0.6, 1.2, 1.5])
    tr = replay_truth(path, 10, DT)  # t = 0, 0.2, ..., 2.0
    assert tr.pos.shape == (11, 2, 2) and tr.exists.dtype == jnp.bool_
    pos, vel, ex = np.asarray(tr.pos), np.asarray(tr.vel), np.asarray(tr.exists)
    # Target 7 (index 1): reproduced at its stamps, interpolated between.
    np.testing.assert_allclose(pos[[0, 5, 10], 1], [[0, 0], [2, 4], [2, 8]], atol=1e-5)
    np.testing.assert_allclose(pos[2, 1], [0.8, 1.6], atol=1e-5)
    np.testing.assert_allclose(pos[7, 1], [2.0, 5.6], atol=1e-5)
    np.testing.assert_allclose(vel[2, 1], [2.0, 4.0], atol=1e-5)
    np.testing.assert_allclose(vel[5, 1], [0.0, 4.0], atol=1e-5)  # segment starting at t = 1
    np.testing.assert_allclose(vel[10, 1], [0.0, 4.0], atol=1e-5)  # last stamp: last segment
    assert ex[:, 1].all()
    # Target 3 (index 0) exists only within [0.6, 1.5].
    np.testing.assert_array_equal(ex[:, 0], (np.arange(11) >= 3) & (np.arange(11) <= 7))
    np.testing.assert_allclose(pos[3, 0], [10.0, 10.0], atol=1e-5)
    np.testing.assert_allclose(pos[6, 0], [10.0, 12.0], atol=1e-5)
    np.testing.assert_allclose(pos[7, 0], [10.0, 12 + 0.2 / 0.3], atol=1e-5)
    np.testing.assert_allclose(vel[3, 0], [0.0, 2.0 / 0.6], atol=1e-4)
    np.testing.assert_allclose(vel[7, 0], [0.0, 1.0 / 0.3], atol=1e-4)
    assert np.all(vel[~ex] == 0.0) and np.isfinite(pos).all()
    # Velocities agree with position differences inside a segment.
    np.testing.assert_allclose((pos[4, 1] - pos[3, 1]) / DT, vel[3, 1], atol=1e-4)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("t,target,x\n0,1,0\n1,1,1\n", r"header has columns t,target,x \(missing y\)"),
        ("time,id,x,y\n0,1,0,0\n", r"missing t, target"),
        ("t,target,x,y\n0,1,0,0\n1,1,abc,0\n", r"line 3: column x = 'abc' is not a number"),
        ("t,target,x,y\n0,1,0,0\n1,1,0\n", r"line 3: missing value in column y"),
        ("t,target,x,y\n0,1,0,0\n1,1,0,nan\n", r"line 3: column y = 'nan' is not finite"),
        ("t,target,x,y\n0,1.5,0,0\n1,1.5,0,0\n", r"line 2: target = '1.5' must be an integer"),
        ("t,target,x,y\n0,1,0,0\n1,1,1,1\n0,2,5,5\n", r"target 2 has only 1 row"),
        ("t,target,x,y\n0,1,0,0\n0,1,1,1\n", r"duplicate row for target 1 at t = 0.0"),
        ("t,target,x,y\n", r"no data rows"),
        ("", r"empty"),
    ],
)
def test_replay_bad_files(tmp_path, text, pattern):
    path = _write(tmp_path, text, "bad.csv")
    with pytest.raises(ValueError, match=pattern) as info:
        read_replay_csv(path)
    assert "bad.csv" in str(info.value)
    with pytest.raises(ValueError, match=pattern):
        replay_truth(path, 5, DT)


def test_replay_missing_file(tmp_path):
    with pytest.raises(ValueError, match="nope.csv: file not found"):
        read_replay_csv(tmp_path / "nope.csv")


# --------------------------------------------------------------------------------------------
# Adapter and key rule
# --------------------------------------------------------------------------------------------


def _route_cfg(**kw):
    """A validated TruthConfig of the parking routes (fields overridden by ``kw``)."""
    routes = tuple(RouteConfig(start=tuple(r[0]), end=tuple(r[1])) for r in PARKING)
    base = dict(kind="route", routes=routes, n_targets=4, speed_range=(1.0, 3.0), **LEVY)
    base.update(kw)
    return TruthConfig(**base)


MAP = MapConfig(x_range=X_RANGE, y_range=Y_RANGE)


class _Recorder:
    """Stands in for a generator and records its arguments (tests the adapter without compiling)."""

    def __init__(self):
        self.calls = []

    def __call__(self, *args, **kwargs):
        self.calls.append((args, kwargs))
        return "sentinel"


def test_generate_truth_dispatch(tmp_path, monkeypatch):
    key = jax.random.PRNGKey(4)
    route, levy = _Recorder(), _Recorder()
    monkeypatch.setattr(truth_mod, "route_truth", route)
    monkeypatch.setattr(truth_mod, "levy_truth", levy)
    assert generate_truth(key, _route_cfg(bend=0.2), MAP, 10, DT) == "sentinel"
    ((args, kwargs),) = route.calls
    assert args[0] is key and args[2:] == (10, DT)
    np.testing.assert_array_equal(args[1], PARKING)
    assert kwargs == dict(bend=0.2, speed_range=(1.0, 3.0), **LEVY)
    via = _route_cfg(
        routes=(
            RouteConfig(start=(0, 0), end=(10, 0), waypoints=((5, 5), (6, 6))),
            RouteConfig(start=(1, 1), end=(2, 2)),
        ),
        n_targets=None,
    )
    generate_truth(key, via, MAP, 3, DT)
    np.testing.assert_array_equal(
        route.calls[1][0][1],
        [[[0, 0], [5, 5], [6, 6], [10, 0]], [[1, 1], [2, 2], [2, 2], [2, 2]]],
    )
    generate_truth(key, _route_cfg(kind="levy", n_targets=3, speed_range=(0.5, 1.0)), MAP, 7, DT)
    ((args, kwargs),) = levy.calls
    assert args[1:] == (3, 7, DT)
    assert kwargs["x_range"] == X_RANGE and kwargs["y_range"] == Y_RANGE
    assert kwargs["speed_range"] == (0.5, 1.0) and "bend" not in kwargs
    generate_truth(key, _route_cfg(kind="levy", n_targets=None), MAP, 7, DT)
    assert levy.calls[1][0][1] == 4  # defaults to the number of routes
    path = _write(tmp_path, "t,target,x,y\n0,1,0,0\n2,1,2,0\n")
    replay = _route_cfg(kind="replay", replay_file=str(path), n_targets=None)
    path.write_text("t,target,x,y\n0,1,9,9\n2,1,9,9\n")  # the truth is the bytes the config read
    rp = generate_truth(key, replay, MAP, 10, DT)
    np.testing.assert_allclose(rp.pos[5, 0], [1.0, 0.0], atol=1e-6)
    path.unlink()  # and it is not read again
    np.testing.assert_array_equal(generate_truth(key, replay, MAP, 10, DT).pos, rp.pos)
    # the configuration refuses what the dispatcher no longer checks
    with pytest.raises(ValueError, match="truth.kind"):
        generate_truth(key, _route_cfg(kind="spline"), MAP, 10, DT)
    with pytest.raises(ValueError, match="truth.n_targets"):
        generate_truth(key, _route_cfg(n_targets=5), MAP, 10, DT)
    with pytest.raises(ValueError, match="truth.replay_file"):
        generate_truth(key, _route_cfg(kind="replay"), MAP, 10, DT)


def test_generate_truth_with_project_config(monkeypatch):
    routes = (
        RouteConfig(start=(27, 1), end=(51, 66), waypoints=((40, 30),)),
        RouteConfig(start=(42, 7), end=(-24, -11)),
    )
    cfg = TruthConfig(kind="route", routes=routes)
    lcfg = TruthConfig(kind="levy", n_targets=3)
    map_cfg = MapConfig()
    route, levy = _Recorder(), _Recorder()
    monkeypatch.setattr(truth_mod, "route_truth", route)
    monkeypatch.setattr(truth_mod, "levy_truth", levy)
    generate_truth(jax.random.PRNGKey(0), cfg, map_cfg, 10, DT)
    np.testing.assert_array_equal(
        route.calls[0][0][1], [[[27, 1], [40, 30], [51, 66]], [[42, 7], [-24, -11], [-24, -11]]]
    )
    assert route.calls[0][1]["bend"] == cfg.bend
    generate_truth(jax.random.PRNGKey(0), lcfg, map_cfg, 10, DT)
    assert levy.calls[0][0][1] == 3
    assert levy.calls[0][1]["x_range"] == tuple(map_cfg.x_range)


def test_trial_truth_key_rule():
    k = trial_truth_key(0, 0, 5, False)
    # Shared: independent of the experiment seed and the trial; depends on truth_seed.
    np.testing.assert_array_equal(k, trial_truth_key(9, 3, 5, False))
    assert not np.array_equal(k, trial_truth_key(0, 0, 6, False))
    # Per trial: depends on (seed, trial), deterministic, and not the trial's own noise key.
    a = trial_truth_key(1, 2, 5, True)
    np.testing.assert_array_equal(a, trial_truth_key(1, 2, 0, True))
    assert not np.array_equal(a, trial_truth_key(1, 3, 5, True))
    assert not np.array_equal(a, trial_truth_key(2, 2, 5, True))
    assert not np.array_equal(a, jax.random.fold_in(jax.random.PRNGKey(1), 2))
    keys = jax.vmap(lambda t: trial_truth_key(1, t, 5, True))(jnp.arange(4))
    np.testing.assert_array_equal(keys[2], a)
    # simulate's rule: the truth key derives from the trial's key alone (no seed, no trial)
    from jaxmtt.sim.closed_loop import trial_key
    from jaxmtt.world.truth import truth_key

    np.testing.assert_array_equal(truth_key(trial_key(1, 2), 5, True), a)
    np.testing.assert_array_equal(truth_key(trial_key(1, 2), 5, False), k)
    np.testing.assert_array_equal(truth_key(None, 5, False), k)
    with pytest.raises(ValueError, match="per_trial"):
        truth_key(None, 5, True)
    shared = jax.vmap(lambda t: trial_truth_key(1, t, 5, False))(jnp.arange(3))
    np.testing.assert_array_equal(shared, np.broadcast_to(np.asarray(k), (3, 2)))
