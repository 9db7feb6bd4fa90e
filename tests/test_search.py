"""Tests of the undetected-target map (``jaxmtt.search``) and the planner's search term.

References written for the tests: numpy loops over cells for the look (the FoV fraction by
fine sub-sampling of each cell, not by the library's closed form), the diffusion stencil, the
fusion rules and the lost-track rule; the numpy Q-value (``tests/references/numpy_qvalue.py``)
extended with the map for the planner. The map kernels run eagerly (``jax.disable_jit()``); the
Q-value and closed-loop checks are compiled (``@pytest.mark.jitted``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from references import numpy_qvalue as ref

from jaxmtt.config import ConfigError, SearchConfig, builtin
from jaxmtt.fleet import FleetState, fleet_params, initial_state
from jaxmtt.planning.belief import Belief, PlanInputs
from jaxmtt.planning.policies import base_policy_decide, make_policy
from jaxmtt.planning.qvalue import plan_values_from_samples, q_values_from_samples
from jaxmtt.search.map import (
    cell_centres,
    fuse_maps,
    look_map,
    plan_window,
    predict_map,
    return_lost,
    search_grid,
)
from jaxmtt.types import CONFIRMED, EMPTY
from jaxmtt.world.occlusion import map_occlusion

PARKING = builtin("parking")
GX, GY = 14, 10  # 10 m x 10 m cells over the 140 x 100 m map (x from -40, y from -20)
X0, Y0 = -40.0, -20.0


def _with_map(sc=PARKING, **planner):
    return dataclasses.replace(
        sc,
        search=SearchConfig(cells_x=GX, cells_y=GY, diffusion=20.0),
        planner=dataclasses.replace(sc.planner, **planner),
    )


def _grid(sc=None, dtype=jnp.float64):
    sc = sc or _with_map()
    return search_grid(sc, map_occlusion(sc.map), dtype)


def _rng_map(seed=0):
    return np.random.default_rng(seed).uniform(0.0, 0.2, size=(GY, GX))


# ---------------------------------------------------------------------------------------------
# the map's kernels against numpy loops
# ---------------------------------------------------------------------------------------------


def test_look_matches_numpy_loop(x64):
    """FoV fraction (fine sub-sampling), p_d and the vegetation's open fraction, cell by cell."""
    sc = _with_map()
    grid = _grid(sc)
    mass = _rng_map()
    cam, fov = np.array([31.0, 19.5]), 22.0  # over the vegetation strip y in [17, 23]
    got = np.asarray(look_map(jnp.asarray(mass), grid, jnp.asarray(cam), fov))
    rects = [tuple(r) for r in sc.map.rects]
    p_d = sc.tracker.p_d
    want = np.empty_like(mass)
    fine = (np.arange(200) + 0.5) / 200
    sub = (np.arange(4) + 0.5) / 4
    for j in range(GY):
        for i in range(GX):
            x0, y0 = X0 + 10.0 * i, Y0 + 10.0 * j
            X, Y = np.meshgrid(x0 + 10 * fine, y0 + 10 * fine)
            frac = np.mean((np.abs(X - cam[0]) <= fov / 2) & (np.abs(Y - cam[1]) <= fov / 2))
            SX, SY = np.meshgrid(x0 + 10 * sub, y0 + 10 * sub)
            pts = np.stack([SX.ravel(), SY.ravel()], -1)
            open_frac = np.mean(~ref.occluded(rects, [], pts))
            want[j, i] = mass[j, i] * (1.0 - p_d * open_frac * frac)
    assert np.any(want < mass) and np.any(want == mass)  # some cells seen, some not
    np.testing.assert_allclose(got, want, atol=2e-4 * mass.max())


def test_prediction_keeps_the_mass_and_matches_the_stencil(x64):
    grid = _grid()
    mass = _rng_map(1)
    got = np.asarray(predict_map(jnp.asarray(mass), grid, 0.2))
    ax, ay = float(grid.ax), float(grid.ay)
    assert 0 < ax <= 0.25
    want = mass.copy()
    for axis, a in ((1, ax), (0, ay)):
        src = want.copy()
        L = src.shape[axis]
        for k in range(L):
            lo, hi = max(k - 1, 0), min(k + 1, L - 1)  # a reflected share stays in place

            def take(idx, src=src, axis=axis):
                return np.take(src, idx, axis=axis)

            new = (1 - 2 * a) * take(k) + a * (take(lo) + take(hi))
            if axis == 1:
                want[:, k] = new
            else:
                want[k, :] = new
    np.testing.assert_allclose(got, want, rtol=1e-12)
    np.testing.assert_allclose(got.sum(), mass.sum(), rtol=1e-12)  # no births: mass kept
    # away from the borders a blob spreads but keeps its mass inside the interior
    blob = np.zeros((GY, GX))
    blob[5, 7] = 1.0
    out = np.asarray(predict_map(jnp.asarray(blob), grid, 0.2))
    assert out[5, 7] < 1.0 and out[5, 6] > 0 and out[4, 7] > 0
    np.testing.assert_allclose(out[1:-1, 1:-1].sum(), 1.0, rtol=1e-12)


def test_births_add_the_rate_times_dt(x64):
    sc = dataclasses.replace(
        _with_map(), search=SearchConfig(cells_x=GX, cells_y=GY, birth_rate=2.0, births="border")
    )
    grid = _grid(sc)
    out = np.asarray(predict_map(jnp.zeros((GY, GX)), grid, 0.5))
    np.testing.assert_allclose(out.sum(), 1.0, rtol=1e-12)
    assert out[2:-2, 2:-2].max() == 0.0 and out[0, 0] > 0


def _metropolis(a):
    """Metropolis weights of an adjacency (diagonal ignored), numpy."""
    n = a.shape[0]
    a = a & ~np.eye(n, dtype=bool)
    d = a.sum(1)
    W = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            if a[i, j]:
                W[i, j] = 1.0 / (1 + max(d[i], d[j]))
        W[i, i] = 1.0 - W[i].sum()
    return W


def _fuse_numpy(masses, adj, links, rule, weights):
    m = masses.copy()
    n = m.shape[0]
    for link in links:
        a = adj & link
        if rule == "min":
            m = np.stack([m[np.flatnonzero(a[i] | (np.arange(n) == i))].min(0) for i in range(n)])
        else:
            W = _metropolis(a)
            m = np.exp(np.einsum("ij,jab->iab", W, np.log(np.maximum(m, 1e-30))))
    return m


@pytest.mark.parametrize("rule", ["min", "geometric"])
def test_fusion_matches_numpy(x64, rule):
    rng = np.random.default_rng(3)
    n = 4
    masses = rng.uniform(0.01, 1.0, size=(n, 3, 5))
    adj = np.array([[0, 1, 0, 0], [1, 0, 1, 1], [0, 1, 0, 0], [0, 1, 0, 0]], bool)
    links = rng.uniform(size=(3, n, n)) > 0.3
    links = links & links.transpose(0, 2, 1) | np.eye(n, dtype=bool)
    got = fuse_maps(
        jnp.asarray(masses),
        jnp.asarray(adj),
        iterations=3,
        rule=rule,
        weights="metropolis",
        links=jnp.asarray(links),
    )
    want = _fuse_numpy(masses, adj, links, rule, "metropolis")
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-10)


def test_lost_confirmed_track_returns_to_its_cell(x64):
    grid = _grid()
    table = initial_state(PARKING, jnp.float64).tables
    one = jax.tree.map(lambda a: a[0], table)
    before = one._replace(
        mean=one.mean.at[0, :2].set(jnp.array([43.0, 27.0])).at[1, :2].set([5.0, 5.0]),
        status=one.status.at[0].set(CONFIRMED).at[1].set(CONFIRMED),
        label=one.label.at[0].set(7).at[1].set(9),
    )
    after = before._replace(status=before.status.at[0].set(EMPTY))  # slot 0 deleted
    out = np.asarray(return_lost(jnp.zeros((GY, GX)), grid, before, after))
    want = np.zeros((GY, GX))
    want[4, 8] = 1.0  # (43, 27) lies in cell x 40-50 (i = 8), y 20-30 (j = 4)
    np.testing.assert_array_equal(out, want)


def test_window_covers_each_cell_once(x64):
    grid = _grid()
    mass = jnp.asarray(_rng_map(4))
    centres = jnp.asarray([[25.0, 10.0], [20.0, 31.0], [99.0, 59.0]])
    win = plan_window(mass, grid, centres, 1)
    cx, cy = (np.asarray(a) for a in cell_centres(grid))
    keys = {}
    for x, y, m in zip(np.asarray(win.cx), np.asarray(win.cy), np.asarray(win.mass), strict=True):
        i, j = int(np.flatnonzero(cx == x)[0]), int(np.flatnonzero(cy == y)[0])
        keys.setdefault((j, i), []).append(m)
    want_cells = set()
    for px, py in np.asarray(centres):
        i0 = min(max(int((px - X0) // 10) - 1, 0), GX - 3)
        j0 = min(max(int((py - Y0) // 10) - 1, 0), GY - 3)
        want_cells |= {(j, i) for j in range(j0, j0 + 3) for i in range(i0, i0 + 3)}
    assert set(keys) == want_cells
    for (j, i), ms in keys.items():  # the mass once, zeros for the repeats
        assert sorted(ms)[-1] == pytest.approx(float(mass[j, i])) and sum(ms) == pytest.approx(
            float(mass[j, i])
        )


def test_config_refuses_map_settings_without_a_map():
    pl = dataclasses.replace(PARKING.planner, search_reward="gospa")
    with pytest.raises(ConfigError, match="search_reward"):
        dataclasses.replace(PARKING, planner=pl)
    with pytest.raises(ConfigError, match="cells_y"):
        SearchConfig(cells_x=4, cells_y=0)
    # the defaults keep every built-in's hash
    assert _with_map().config_hash() != PARKING.config_hash()
    assert dataclasses.replace(PARKING, search=SearchConfig()).config_hash() == (
        PARKING.config_hash()
    )


# ---------------------------------------------------------------------------------------------
# the planner's search term against the numpy Q-value with the map
# ---------------------------------------------------------------------------------------------

MEAN = np.array([[27.0, 5.0, 1.0, 1.0], [70.0, 50.0, 0.0, 0.0], [30.0, 20.0, 0.5, 0.0]])
VALID = np.array([True, False, True])
COV = np.stack([np.diag([4.0, 4.0, 1.0, 1.0]), np.eye(4) * 100, np.diag([1.0, 0.5, 0.3, 0.3])])
START = np.array([a.start for a in PARKING.agents])
U = np.array(
    [
        [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
        [[0.0, 5.0], [3.0, 0.0], [0.0, -4.0]],
        [[5.0, 0.0], [-1.0, 2.0], [2.0, -2.0]],
    ]
)


def _q_world(search, search_reward, comm_range=200.0):
    sc = _with_map(samples=3, horizon=3, search=search, search_reward=search_reward)
    return dataclasses.replace(
        sc, consensus=dataclasses.replace(sc.consensus, comm_range=comm_range)
    )


def _trajs(sc):
    rng = np.random.default_rng(5)
    F, Q = ref.ncv(sc.sim.period, sc.target_sigma_a)
    out = np.zeros((3, 4, len(MEAN), 4))
    for s in range(3):
        for t in range(len(MEAN)):
            x = MEAN[t] + np.linalg.cholesky(COV[t]) @ rng.normal(size=4)
            out[s, 0, t] = x
            for k in range(3):
                x = F @ x + np.linalg.cholesky(Q) @ rng.normal(size=4)
                out[s, k + 1, t] = x
    return out


def _inputs(sc, mass):
    params = fleet_params(sc, jnp.float64)
    belief = Belief(jnp.asarray(MEAN), jnp.asarray(COV), jnp.asarray(VALID))
    win = plan_window(jnp.asarray(mass), params.search, jnp.asarray(START), 1)
    return PlanInputs(belief, jnp.asarray(START), params, win), win


def _numpy_window(win, sc, reward):
    return dict(
        cx=np.asarray(win.cx),
        cy=np.asarray(win.cy),
        open=np.asarray(win.open),
        mass=np.asarray(win.mass),
        wx=float(win.wx),
        wy=float(win.wy),
        p_d=sc.tracker.p_d,
        cutoff=sc.planner.search_cutoff,
        reward=reward,
    )


_Q = jax.jit(q_values_from_samples, static_argnames=("scenario", "impl"))


@pytest.mark.jitted
@pytest.mark.parametrize("impl", ["fused", "reference"])
@pytest.mark.parametrize("search,comm_range", [("map", 200.0), ("uncertain", 200.0), ("map", 22.0)])
def test_search_term_matches_numpy(x64, impl, search, comm_range):
    """Both implementations against numpy: the looks, the term and the map-seeking base policy
    (the complete-graph path at 200 m, the per-agent path at 22 m)."""
    sc = _q_world(search, "gospa", comm_range)
    mass = _rng_map(6)
    inputs, win = _inputs(sc, mass)
    trajs = _trajs(sc)
    got = np.asarray(_Q(jnp.asarray(trajs), None, inputs, jnp.asarray(U), scenario=sc, impl=impl))
    want = ref.q_values(trajs, MEAN, COV, VALID, START, U, sc, window=_numpy_window(win, sc, True))
    plain = ref.q_values(
        trajs, MEAN, COV, VALID, START, U, sc, window=_numpy_window(win, sc, False)
    )
    assert np.ptp(want - plain) > 1.0  # the term separates the candidates
    np.testing.assert_allclose(got, want, rtol=1e-9)


@pytest.mark.jitted
@pytest.mark.parametrize("comm_range", [200.0, 22.0])
def test_soft_q_of_the_map_search_tends_to_the_hard_q_and_has_its_gradient(x64, comm_range):
    """The gradient optimiser's soft Q-value with the map-seeking base policy and the search
    term (``jaxmtt.planning.soft``): with edge and temperature 1e-7 it is the hard Q-value
    (relative 1e-9); at edge 1 m its gradient equals central differences. Would catch a soft
    cell choice that does not tend to ``choose_cell``'s, or a NaN from the soft choice's logs
    of empty cells."""
    from jaxmtt.planning.soft import Soft

    sc = _q_world("map", "gospa", comm_range)
    inputs, _ = _inputs(sc, _rng_map(6))
    trajs = jnp.asarray(_trajs(sc))

    def hard(u):  # test_search_term_matches_numpy's compiled program (same scenario, shapes)
        return _Q(trajs, None, inputs, u, scenario=sc, impl="fused")

    # ONE compiled soft program serves every soft evaluation: the value (per candidate, the
    # aux output) and the reverse-mode gradient of its sum, at any edge and temperature
    # (a jitted soft value plus jax.grad of it outside jit: two soft programs, the grad's
    # halves compiled separately; measured 2026-12-24, one process each: 39 s against 30 s)
    @jax.jit
    def soft_value_and_grad(u, edge, choice):
        def total(x):
            values = q_values_from_samples(trajs, None, inputs, x, sc, soft=Soft(edge, choice))
            return jnp.sum(values), values

        (_, values), g = jax.value_and_grad(total, has_aux=True)(u)
        return values, g

    u = jnp.asarray(U) + 0.3  # off the hover point (a zero velocity has no heading)
    tiny = jnp.asarray(1e-7)
    np.testing.assert_allclose(
        np.asarray(soft_value_and_grad(u, tiny, tiny)[0]), np.asarray(hard(u)), rtol=1e-9
    )
    edge, choice = jnp.asarray(1.0), jnp.asarray(0.3)
    g = soft_value_and_grad(u, edge, choice)[1]
    assert np.all(np.isfinite(np.asarray(g)))
    d = jnp.asarray(np.random.default_rng(2).normal(size=u.shape))
    h = 1e-5
    plus, minus = (soft_value_and_grad(u + s * h * d, edge, choice)[0] for s in (1, -1))
    fd = (plus - minus) / (2 * h)
    np.testing.assert_allclose(
        np.asarray(jnp.sum(g * d, axis=(1, 2))), np.asarray(fd), rtol=1e-5, atol=1e-6
    )


_PLAN = jax.jit(plan_values_from_samples, static_argnames=("scenario", "impl"))


@pytest.mark.jitted
def test_search_term_of_nbo_plans_matches_numpy(x64):
    """NBO's multi-period plans with a ``planned`` mask (agent 1 flies its base policy) on the
    nominal-style single trajectory, fused kernel, per-agent path."""
    sc = _q_world("map", "gospa", 22.0)
    inputs, win = _inputs(sc, _rng_map(7))
    trajs = _trajs(sc)[:1]
    rng = np.random.default_rng(8)
    plans = rng.uniform(-4.0, 4.0, size=(4, 3, 3, 2))
    planned = np.array([[True, False, True]] * 3)
    got = _PLAN(
        jnp.asarray(trajs), None, inputs, jnp.asarray(plans), jnp.asarray(planned), scenario=sc
    )
    want = ref.plan_values(
        trajs, MEAN, COV, VALID, START, plans, sc, planned, window=_numpy_window(win, sc, True)
    )
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-9)


@pytest.mark.jitted
@pytest.mark.parametrize("impl", ["fused", "reference"])
def test_zero_mass_gives_todays_q_bit_for_bit(x64, impl):
    today = _q_world("uncertain", "none")
    with_term = _q_world("uncertain", "gospa")
    trajs = jnp.asarray(_trajs(today))
    inputs, _ = _inputs(with_term, np.zeros((GY, GX)))
    q0 = _Q(trajs, None, inputs._replace(window=None), jnp.asarray(U), scenario=today, impl=impl)
    q1 = _Q(trajs, None, inputs, jnp.asarray(U), scenario=with_term, impl=impl)
    np.testing.assert_array_equal(np.asarray(q1), np.asarray(q0))


@pytest.mark.jitted
def test_agent_with_an_empty_picture_flies_toward_the_mass():
    """The base policy (map search) and the agent-by-agent planner (search term) both head to
    the one cell that holds mass when the agent has no track (4 samples: with no track the
    sampled targets play no part)."""
    sc = _with_map(search="map", search_reward="gospa", samples=4)
    params = fleet_params(sc)
    state = initial_state(sc)
    mass = jnp.zeros((3, GY, GX)).at[:, 8, 12].set(1.0)  # cell centre (85, 65)
    state = state._replace(search=mass)
    target = jnp.array([85.0, 65.0])
    u_base = jax.jit(base_policy_decide(sc))(None, state, params)
    u_plan = jax.jit(make_policy("agent-by-agent", sc))(jax.random.PRNGKey(0), state, params)
    for u in (u_base, u_plan):
        d = target - state.agents.pos
        cos = jnp.sum(u * d, -1) / (jnp.linalg.norm(u, axis=-1) * jnp.linalg.norm(d, axis=-1))
        assert np.all(np.asarray(cos) > 0.9), np.asarray(u)


@pytest.mark.jitted
def test_closed_loop_map_falls_where_the_cameras_look():
    """Two epochs of the closed loop with the map (compiled): every agent's mass falls below the
    prior, the fleet's minimum map holds at most the least of the agents' masses, and the cells
    around the cameras lost most of their mass while far cells kept theirs (plus diffusion)."""
    import jaxmtt

    sc = _with_map(search="map")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, epochs=2))
    decide = make_policy("base", sc)
    res = jax.jit(lambda k: jaxmtt.simulate(k, sc, decide))(jaxmtt.trial_key(0, 0))
    mass = np.asarray(res.search_mass)
    prior = sc.num_targets / (GX * GY)
    assert mass.shape == (2, 3) and np.all(mass < sc.num_targets) and np.all(mass > 0)
    fleet = np.asarray(res.search_map)
    assert fleet.shape == (2, GY, GX)
    assert fleet[-1].sum() <= mass[-1].min() + 1e-5
    pos = np.asarray(res.agent_pos[-1])
    for x, y in pos:
        i, j = int((x - X0) // 10), int((y - Y0) // 10)
        assert fleet[-1, j, i] < 0.2 * prior
    assert fleet[-1, -1, -1] == pytest.approx(prior, rel=0.05)  # the far corner


def test_state_of_a_scenario_without_map_has_none():
    assert initial_state(PARKING).search is None
    assert fleet_params(PARKING).search is None
    assert isinstance(initial_state(_with_map()), FleetState)
