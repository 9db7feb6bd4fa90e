"""Rollout policies: improvement over the base policy, jit equality, one compile per trial."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.config.toml_io import load_scenario
from jaxmtt.fleet import FleetState, fleet_params
from jaxmtt.planning.policies import (
    POLICY_NAMES,
    all_at_once_decide,
    base_policy_decide,
    make_policy,
    optimise_agents,
)
from jaxmtt.sim.closed_loop import simulate, trial_key
from jaxmtt.types import CONFIRMED, AgentState


def _small(sc, **planner):
    kw = dict(samples=8, horizon=2, population=8, generations=3, all_at_once_population_per_dim=4)
    kw.update(planner)
    return dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, **kw))


#: The planner of the tests that share the independent scheme's programs (below): MCR with 4
#: samples and 2 DE generations, NBO with 2 candidates per dimension and 10 generations.
_SHARED = dict(samples=4, generations=2, nbo_population_per_dim=2, nbo_generations=10)


@functools.cache
def _independent_programs(sc):
    """The independent (MCR dec-POMDP) policy and the all-at-once optimisation with the agent
    index traced, each compiled once for the tests of ``sc`` that run them."""
    return jax.jit(make_policy("independent", sc)), jax.jit(all_at_once_decide(sc).optimise)


@functools.cache
def _jit_base(sc):
    """The base policy of ``sc``, compiled once for the tests that run it."""
    return jax.jit(base_policy_decide(sc))


@functools.cache
def _turns_program(sc):
    """Algorithm 1 on a decision, compiled once (``key, state, params`` as arguments): the base
    actions, ``optimise_agents``'s ``(u, q_before, q_after)`` and, for the whole fleet
    (``local_agents = 0``), every turn's Q recomputed from agent ``k``'s own belief and samples
    (the same keys) for three joint actions ``[n, 3]``: agents ``< k`` at their new velocities
    and agents ``>= k`` at base (``before``), agents ``<= k`` at their new velocities
    (``after``), and every agent at base."""
    from jaxmtt.planning.policies import agent_belief, agent_window
    from jaxmtt.planning.qvalue import PlanInputs, draw_samples, q_values_from_samples

    @jax.jit
    def run(key, state, params):
        base_u = base_policy_decide(sc)(None, state, params)
        u, q_before, q_after = optimise_agents(key, state, params, sc, base_u)
        if sc.planner.local_agents:
            return base_u, u, q_before, q_after, None
        n = state.agents.pos.shape[0]

        def q_of(k, joint_actions):  # agent k's Q, on its belief and its turn's samples
            k_samples = jax.random.split(jax.random.fold_in(key, k))[0]
            belief = agent_belief(state, sc, k)
            window = agent_window(state, params, sc, k, state.agents.pos[k][None])
            trajs, scan_keys = draw_samples(k_samples, belief, sc)
            inputs = PlanInputs(belief, state.agents.pos, params, window)
            return q_values_from_samples(trajs, scan_keys, inputs, joint_actions, sc)

        first = jnp.arange(n)[None, :, None]  # agent index
        turns = jnp.arange(n)[:, None, None]  # turn k
        before = jnp.where(first < turns, u, base_u)  # [k, n, 2]: agents < k moved
        after = jnp.where(first <= turns, u, base_u)
        q = [q_of(k, jnp.stack([before[k], after[k], base_u])) for k in range(n)]
        return base_u, u, q_before, q_after, jnp.stack(q)

    return run


@pytest.fixture(scope="module")
def decision_state():
    """The fleet after 4 base-policy epochs of a parking trial (tracks confirmed)."""
    sc = load_scenario("parking")
    sc4 = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, epochs=4))
    with jax.disable_jit(False):
        res = jax.jit(lambda k: simulate(k, sc4, make_policy("base", sc4)))(trial_key(0, 0))
    tables = jax.tree.map(lambda a: a[-1], res.tables)
    agents = AgentState(res.agent_pos[-1], res.agent_theta[-1], jnp.asarray(res.control[-1]))
    state = FleetState(agents, tables, jnp.zeros(3, jnp.int32), jnp.asarray(res.control[-1]))
    assert int(jnp.min(jnp.sum(tables.status == CONFIRMED, axis=-1))) >= 2
    return sc, state, fleet_params(sc)


def test_policy_names():
    # the three decision schemes, each with MCR (the paper's rollout) and NBO
    schemes = ("agent-by-agent", "all-at-once", "independent")
    assert set(POLICY_NAMES) == {"base", "greedy", *schemes, *(f"nbo-{s}" for s in schemes)}
    with pytest.raises(ValueError, match="policy"):
        make_policy("nope", load_scenario("parking"))


@pytest.mark.jitted
@pytest.mark.parametrize("local", [0, 2])  # the whole fleet, and a local fleet of 2 of the 3
def test_agent_by_agent_steps_never_lower_q(decision_state, local):
    """Every turn keeps at least the Q before it, within v_max, and DE improves on the base
    policy somewhere. (The whole fleet's program, key 1, is also the one that
    ``test_agent_by_agent_turn_sees_the_earlier_agents_choices`` checks: one compile.)"""
    sc, state, params = decision_state
    sc = _small(sc, population=8, generations=4, local_agents=local)
    run = _turns_program(sc)

    for k in range(2):
        base_u, u, q_before, q_after, _ = run(jax.random.PRNGKey(k), state, params)
        assert np.all(np.asarray(q_after) >= np.asarray(q_before) - 1e-4 * np.abs(q_before))
        assert np.all(np.linalg.norm(np.asarray(u), axis=-1) <= np.asarray(params.v_max) + 1e-4)
    # DE does find something better than the base policy in at least one agent's turn
    assert np.any(np.asarray(q_after) > np.asarray(q_before) * (1 + 1e-3))


@pytest.mark.jitted
def test_gradient_planner_never_below_its_seeds(decision_state):
    """Agent-by-agent with ``optimizer = "gradient"`` on a parking decision: every turn's hard
    Q after is at least the Q before (the base action is a start and every iterate is scored)
    and the velocities stay within v_max (the optimiser's jitted-vs-eager check is on a toy
    objective, ``tests/test_gradient.py``)."""
    sc, state, params = decision_state
    sc = _small(sc, samples=4, optimizer="gradient", gradient_steps=2, gradient_starts=3)

    def run(key):
        base_u = base_policy_decide(sc)(None, state, params)
        return optimise_agents(key, state, params, sc, base_u)

    u, q_before, q_after = jax.jit(run)(jax.random.PRNGKey(1))
    assert np.all(np.asarray(q_after) >= np.asarray(q_before))
    assert np.all(np.linalg.norm(np.asarray(u), axis=-1) <= np.asarray(params.v_max) + 1e-4)


@pytest.mark.jitted
def test_all_at_once_not_below_base(decision_state):
    """The all-at-once optimisation (agent 0's belief, the index traced: the program that
    ``test_independent_agent_plans_on_its_own_table_and_flies_its_own_part`` runs) keeps at
    least the base policy's Q."""
    sc, state, params = decision_state
    sc = _small(sc, **_SHARED)
    opt = _independent_programs(sc)[1]
    for k in range(2):
        u, q_base, q_best = opt(jax.random.PRNGKey(k), state, params, jnp.int32(0))
        assert float(q_best) >= float(q_base) - 1e-4 * abs(float(q_base))


@pytest.mark.jitted
def test_jitted_decision_equals_unjitted(decision_state):
    """The planner entry point (Algorithm 1: DE + Q-value + base policy) jitted vs eager.

    Greedy is agent-by-agent with horizon 1; the short horizon keeps the eager run cheap.
    """
    sc, state, params = decision_state
    sc = _small(sc, samples=2, population=4, generations=1)
    _assert_jit_equals_eager(make_policy("greedy", sc), state, params)


def _assert_jit_equals_eager(decide, state, params, seed=3):
    key = jax.random.PRNGKey(seed)
    u_jit = jax.jit(decide)(key, state, params)
    with jax.disable_jit():
        u_eager = decide(key, state, params)
    np.testing.assert_allclose(np.asarray(u_jit), np.asarray(u_eager), rtol=1e-4, atol=1e-4)


@pytest.mark.jitted
def test_nbo_and_dec_pomdp_policies_decide(decision_state):
    """The three NBO schemes, compiled in one program, and the MCR dec-POMDP scheme (the program
    of ``test_independent_agent_plans_on_its_own_table_and_flies_its_own_part``): velocities
    within ``v_max`` that differ from the base policy's. (The planner's jitted-vs-eager check is
    greedy's, below; the NBO objective itself is checked eagerly in ``tests/test_nbo.py``.)"""
    sc, state, params = decision_state
    sc = _small(sc, **_SHARED)
    names = ("independent", "nbo-agent-by-agent", "nbo-all-at-once", "nbo-independent")
    nbo = jax.jit(lambda k, s, p: tuple(make_policy(n, sc)(k, s, p) for n in names[1:]))
    key = jax.random.PRNGKey(0)
    outs = (_independent_programs(sc)[0](key, state, params), *nbo(key, state, params))
    base = np.asarray(base_policy_decide(sc)(None, state, params))
    v_max = np.asarray(params.v_max)
    for name, u in zip(names, outs, strict=True):
        u = np.asarray(u)
        assert u.shape == (3, 2) and np.all(np.isfinite(u)), name
        assert np.all(np.linalg.norm(u, axis=-1) <= v_max + 1e-4), name
        assert not np.allclose(u, base, atol=1e-3), name


@pytest.mark.jitted
def test_forty_epoch_trial_compiles_once():
    """One compile of the agent-by-agent trial program serves two trials and an edit of numbers
    only (DE F and CR, detection probability, a camera's alpha: jaxmtt.numbers)."""
    from jaxmtt.experiments.executor import scenario_numbers, trial_function, trial_program

    sc = _small(load_scenario("parking"), samples=2, population=4, generations=1)
    edited = dataclasses.replace(
        sc,
        planner=dataclasses.replace(sc.planner, de_f=0.5, de_cr=0.7),
        tracker=dataclasses.replace(sc.tracker, p_d=0.8),
        agents=(
            dataclasses.replace(
                sc.agents[0], sensor=dataclasses.replace(sc.agents[0].sensor, alpha=0.3)
            ),
            *sc.agents[1:],
        ),
    )
    outs = [
        trial_function(s, "agent-by-agent", 1)(trial_key(1, t), t)
        for t, s in enumerate((sc, edited))
    ]
    assert trial_program(scenario_numbers(sc)[0], "agent-by-agent")._cache_size() == 1
    assert outs[0].ospa_fleet.shape == (sc.sim.epochs,) == (40,)
    assert np.all(np.isfinite(np.asarray(outs[1].ospa_fleet)))


def _lone_track_state(sc, track_xy, n_tracks=1):
    """Agents at their starts; every agent holds the same confirmed track(s) at ``track_xy``."""
    from jaxmtt.fleet import initial_state

    st = initial_state(sc)
    T = st.tables.status.shape[1]
    mean = np.zeros((T, 4), np.float32)
    mean[:n_tracks, :2] = track_xy
    status = np.zeros(T, np.int32)
    status[:n_tracks] = CONFIRMED
    cov = np.broadcast_to(np.eye(4, dtype=np.float32) * 50.0, (T, 4, 4))
    n = len(sc.agents)
    tables = st.tables._replace(
        mean=jnp.broadcast_to(jnp.asarray(mean), (n, T, 4)),
        cov=jnp.broadcast_to(jnp.asarray(cov), (n, T, 4, 4)),
        status=jnp.broadcast_to(jnp.asarray(status), (n, T)),
    )
    return st._replace(tables=tables)


@pytest.mark.jitted
@pytest.mark.parametrize("search", ["uncertain", "none"])
def test_base_policy_moves_whenever_a_track_exists_that_nobody_sees(search):
    sc = load_scenario("parking")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, search=search))
    params = fleet_params(sc)
    # a coasting track in the far corner, beyond every agent's d0 (about 28-35 m)
    st = _lone_track_state(sc, (95.0, 75.0))
    u = np.asarray(_jit_base(sc)(None, st, params))
    speeds = np.linalg.norm(u, axis=1)
    if search == "uncertain":
        assert np.all(speeds > 4.9)  # every agent flies (at v0) toward it
        to_track = np.array([95.0, 75.0]) - np.asarray(st.agents.pos)
        cos = np.sum(u * to_track, axis=1) / (speeds * np.linalg.norm(to_track, axis=1))
        np.testing.assert_allclose(cos, 1.0, atol=1e-5)
    else:
        np.testing.assert_array_equal(speeds, 0.0)  # the paper's rule alone: hover


@pytest.mark.jitted
def test_coverage_bounce_flies_and_reflects_at_the_border():
    sc = load_scenario("parking")
    sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, coverage="bounce"))
    params = fleet_params(sc)
    st = _lone_track_state(sc, (0.0, 0.0), n_tracks=0)  # no track at all
    decide = jax.jit(base_policy_decide(sc))
    u = np.asarray(decide(None, st, params))
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 5.0, rtol=1e-5)
    assert len({tuple(np.round(v, 3)) for v in u}) == 3  # a different heading per agent
    # flying east next to the east border (x_max 100, half FoV 10): the x component reverses
    agents = st.agents._replace(
        pos=jnp.asarray([[88.0, 30.0], [50.0, 30.0], [50.0, 30.0]]),
        vel=jnp.asarray([[4.0, 3.0], [4.0, 3.0], [0.0, 0.0]]),
    )
    u2 = np.asarray(decide(None, st._replace(agents=agents), params))
    np.testing.assert_allclose(u2[0], [-4.0, 3.0], atol=1e-5)
    np.testing.assert_allclose(u2[1], [4.0, 3.0], atol=1e-5)  # far from the border: straight on
    # with a track the base policy is the paper's again (hover on top of it here)
    with_track = _lone_track_state(sc, (25.0, 10.0))
    np.testing.assert_allclose(np.asarray(decide(None, with_track, params))[0], 0.0, atol=1e-6)


def test_sweep_regions_of_the_swarm_grid_are_its_cells():
    """The lawnmower's regions of the swarm's 6 x 4 grid of starts are the grid's cells (a
    numpy reference), also with the numbers traced (``jax.jit``), and ``fleet_params`` holds
    them; starts not on a grid get the rule's rectangles (here: bands of a column)."""
    from jaxmtt.config.builtin_scenarios import SWARM_GRID, SWARM_X, SWARM_Y
    from jaxmtt.fleet import sweep_regions

    sc = load_scenario("swarm")
    starts = np.asarray([a.start for a in sc.agents], np.float32)
    bounds = np.asarray([*SWARM_X, *SWARM_Y], np.float32)
    (cols, rows), w, h = SWARM_GRID, SWARM_X[1] / SWARM_GRID[0], SWARM_Y[1] / SWARM_GRID[1]
    cells = np.asarray(
        [[c * w, (c + 1) * w, r * h, (r + 1) * h] for r in range(rows) for c in range(cols)]
    )
    np.testing.assert_allclose(np.asarray(sweep_regions(starts, bounds)), cells, atol=1e-4)
    traced = jax.jit(sweep_regions)(jnp.asarray(starts), jnp.asarray(bounds))
    np.testing.assert_allclose(np.asarray(traced), cells, atol=1e-4)
    params = fleet_params(sc, map_circles=jnp.zeros((1, 3), jnp.float32))
    np.testing.assert_allclose(np.asarray(params.regions), cells, atol=1e-4)
    # parking: three starts one above the other (more along y than x): three bands of the map
    pk = load_scenario("parking")
    np.testing.assert_allclose(
        np.asarray(fleet_params(pk).regions),
        [[-40, 100, -20, 20.5], [-40, 100, 20.5, 40.5], [-40, 100, 40.5, 80]],
        atol=1e-5,
    )


def _fly_lawnmower(regions, fov, starts, *, v0=5.0, period=1.0, epochs=400):
    """Plain numpy Euler steps of the jitted lawnmower velocity (every agent at once)."""
    from jaxmtt.planning.base_policy import lawnmower_velocity

    f = jax.jit(jax.vmap(lambda p, r, s: lawnmower_velocity(p, r, s, v0=v0, period=period)))
    pos = np.asarray(starts, np.float32)
    traj, vels = [], []
    for _ in range(epochs):
        v = np.asarray(f(jnp.asarray(pos), jnp.asarray(regions), jnp.asarray(fov)))
        traj.append(pos)
        vels.append(v)
        pos = (pos + period * v).astype(np.float32)
    return np.stack(traj, 1), np.stack(vels, 1)  # [n, epochs, 2]


@pytest.mark.jitted
def test_lawnmower_sweeps_its_region_row_by_row():
    """Flown for 400 periods, every agent sweeps its rows in order (its start's row, the next,
    ..., the last, back to row 0, ...) along the row centres, at most at ``v0``, never leaving
    its region, and its camera sees every point of the region. The swarm's 24 cells (rows of
    the FoV 20, 22, 25 m: 4 rows), and two odd regions: 6 rows of a wide, low one (FoV 10 m)
    and a region lower than the FoV (2 rows)."""
    from jaxmtt.fleet import sweep_regions
    from jaxmtt.planning.base_policy import lawnmower_rows

    sc = load_scenario("swarm")
    starts = np.asarray([a.start for a in sc.agents], np.float32)
    regions = np.asarray(sweep_regions(starts, np.asarray([0, 400, 0, 300], np.float32)))
    fov = np.asarray([a.sensor.fov for a in sc.agents], np.float32)
    regions = np.concatenate([regions, [[500, 600, 0, 50], [700, 760, 0, 12]]]).astype(np.float32)
    fov = np.concatenate([fov, [10.0, 20.0]]).astype(np.float32)
    starts = np.concatenate([starts, [[550, 30], [730, 6]]]).astype(np.float32)
    v0, period = 5.0, 1.0
    traj, vels = _fly_lawnmower(regions, fov, starts, v0=v0, period=period)
    speed = np.linalg.norm(vels, axis=-1)
    assert speed.max() <= v0 * (1 + 1e-5)
    for i, ((x0, x1, y0, y1), s) in enumerate(zip(regions, fov, strict=True)):
        p = traj[i]
        tol = 1e-3
        assert p[:, 0].min() >= x0 - tol and p[:, 0].max() <= x1 + tol, i
        assert p[:, 1].min() >= y0 - tol and p[:, 1].max() <= y1 + tol, i
        R, hr = (float(a) for a in lawnmower_rows(jnp.asarray(regions[i]), jnp.asarray(s)))
        R = int(R)
        assert R % 2 == 0 and hr <= s + 1e-4
        # the rows swept (flying along x on a row's centre), in the order flown
        centres = y0 + (np.arange(R) + 0.5) * hr
        k = np.argmin(np.abs(p[:, 1:2] - centres[None]), axis=1)
        on = (np.abs(p[:, 1] - centres[k]) < 1e-3) & (np.abs(vels[i, :, 0]) > 0)
        seq = [int(r) for j, r in enumerate(k[on]) if j == 0 or r != k[on][j - 1]]
        assert len(seq) >= 2 * R, (i, seq)
        assert all(b == (a + 1) % R for a, b in zip(seq, seq[1:], strict=False)), (i, seq)
        # even rows fly +x, odd rows -x
        vx = vels[i, on, 0]
        assert np.all(np.where(k[on] % 2 == 0, vx > 0, vx < 0)), i
        # the camera (side s, centred on the agent) has seen every point of the region
        gx, gy = np.meshgrid(np.linspace(x0, x1, 41), np.linspace(y0, y1, 41))
        pts = np.stack([gx.ravel(), gy.ravel()], -1)
        cheb = np.max(np.abs(pts[:, None, :] - p[None, :, :]), axis=-1).min(axis=1)
        assert cheb.max() <= s / 2 + 1e-3, (i, cheb.max())


@pytest.mark.jitted
def test_lawnmower_coverage_only_for_agents_without_tracks():
    """``coverage = "lawnmower"``: an agent with a confirmed track flies the paper's base policy
    as with ``"hover"``; one with none sweeps its region; the pure sweep
    (``lawnmower_decide``) sweeps whatever the tracks."""
    from jaxmtt.planning.base_policy import lawnmower_velocity
    from jaxmtt.planning.policies import lawnmower_decide

    sc = load_scenario("parking")
    lawn = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, coverage="lawnmower"))
    params = fleet_params(sc)
    st = _lone_track_state(sc, (40.0, 20.0))
    status = np.asarray(st.tables.status).copy()
    status[2] = 0  # agent 2 holds no track at all
    st = st._replace(tables=st.tables._replace(status=jnp.asarray(status)))
    u_hover = np.asarray(_jit_base(sc)(None, st, params))
    u_lawn = np.asarray(jax.jit(base_policy_decide(lawn))(None, st, params))
    np.testing.assert_allclose(u_lawn[:2], u_hover[:2], atol=1e-6)
    assert np.all(np.linalg.norm(u_lawn[:2], axis=1) > 4.9)  # toward the track
    np.testing.assert_allclose(u_hover[2], 0.0, atol=1e-6)
    sweep = np.asarray(
        jax.vmap(lambda p, r, s: lawnmower_velocity(p, r, s, v0=5.0, period=sc.sim.period))(
            st.agents.pos, params.regions, params.cams.fov
        )
    )
    np.testing.assert_allclose(u_lawn[2], sweep[2], atol=1e-6)
    np.testing.assert_allclose(sweep[2], [0.0, 0.375], atol=1e-5)  # onto its row's centre line
    pure = np.asarray(jax.jit(lawnmower_decide(sc))(None, st, params))
    np.testing.assert_allclose(pure, sweep, atol=1e-6)


def test_planning_belief_keeps_the_uncertain_or_the_near_tracks():
    """More confirmed tracks than slots: the default drops the most certain; ``near`` keeps
    those nearest to the planning agent (brute-force order); unconfirmed slots never enter."""
    from jaxmtt.planning.policies import planning_belief
    from jaxmtt.tracks.management import empty_table

    rng = np.random.default_rng(4)
    T = 8
    t = empty_table(T, 5)
    mean = np.zeros((T, 4), np.float32)
    mean[:, :2] = rng.uniform(-50, 50, size=(T, 2))
    scale = rng.uniform(0.5, 20.0, T).astype(np.float32)
    status = np.full(T, CONFIRMED, np.int32)
    status[3] = 0  # an empty slot, nearest of all
    mean[3, :2] = (1.0, 1.0)
    t = t._replace(
        mean=jnp.asarray(mean),
        cov=jnp.asarray(np.eye(4, dtype=np.float32)[None] * scale[:, None, None]),
        status=jnp.asarray(status),
    )
    confirmed = [k for k in range(T) if status[k] == CONFIRMED]
    by_cov = sorted(confirmed, key=lambda k: -scale[k])[:4]  # most uncertain first
    b = planning_belief(t, 4)
    np.testing.assert_allclose(np.asarray(b.mean), mean[by_cov], rtol=1e-6)
    near = np.array([0.0, 0.0], np.float32)
    by_dist = sorted(confirmed, key=lambda k: np.sum((mean[k, :2] - near) ** 2))[:4]
    b = planning_belief(t, 4, near=jnp.asarray(near))
    np.testing.assert_allclose(np.asarray(b.mean), mean[by_dist], rtol=1e-6)
    assert bool(jnp.all(b.valid))


@pytest.mark.jitted
def test_independent_agent_plans_on_its_own_table_and_flies_its_own_part(decision_state):
    """The MCR dec-POMDP scheme: agent ``i``'s velocity depends on its own table only (emptying
    agent 1's table changes agent 1's velocity and nobody else's, bit for bit, and handing
    every agent agent ``i``'s table leaves agent ``i``'s velocity unchanged), and it is entry
    ``i`` of the all-at-once optimisation run on agent ``i``'s own picture of the fleet."""
    from jaxmtt.planning.policies import as_seen_by
    from jaxmtt.tracks.management import empty_table

    sc, state, params = decision_state
    sc = _small(sc, **_SHARED)
    n = state.agents.pos.shape[0]
    T, W = state.tables.status.shape[1], state.tables.history.shape[-1]
    blank = empty_table(T, W)
    emptied = state._replace(tables=jax.tree.map(lambda a, b: a.at[1].set(b), state.tables, blank))
    decide, joint = _independent_programs(sc)
    key = jax.random.PRNGKey(2)
    u = np.asarray(decide(key, state, params))
    u_emptied = np.asarray(decide(key, emptied, params))
    keep = np.arange(n) != 1
    np.testing.assert_array_equal(u_emptied[keep], u[keep])
    assert not np.allclose(u_emptied[1], u[1], atol=1e-3)
    for i in range(n):
        seen = as_seen_by(state, i)
        assert np.asarray(decide(key, seen, params))[i].tolist() == u[i].tolist(), i
        u_joint = np.asarray(joint(jax.random.fold_in(key, i), seen, params, jnp.int32(i))[0])
        np.testing.assert_allclose(u[i], u_joint[i], atol=1e-4, err_msg=str(i))
    assert not np.allclose(u, base_policy_decide(sc)(None, state, params), atol=1e-3)


@pytest.mark.jitted
def test_agent_by_agent_turn_sees_the_earlier_agents_choices(decision_state):
    """Sequential MCR (Algorithm 1): agent ``k``'s turn scores the joint action with agents
    ``< k`` at their new velocities and agents ``>= k`` at the base policy's. ``q_before[k]``
    and ``q_after[k]`` are recomputed from agent ``k``'s own belief and samples (the same keys);
    the Q of the joint action with the earlier agents at base instead differs, so a turn that
    ignored the intents before it would fail the check."""
    sc, state, params = decision_state
    sc = _small(sc, population=8, generations=4)
    assert sc.planner.local_agents == 0
    # the program of test_agent_by_agent_steps_never_lower_q[0] (one compile for both)
    run = _turns_program(sc)
    key = jax.random.PRNGKey(1)
    base_u, u, q_before, q_after, q = (np.asarray(a) for a in run(key, state, params))
    assert not np.allclose(u[0], base_u[0], atol=1e-3)  # agent 0 did change its action
    np.testing.assert_allclose(q_before, q[:, 0], rtol=1e-4)
    np.testing.assert_allclose(q_after, q[:, 1], rtol=1e-4)
    # the earlier agents' choices matter to a later turn's value
    assert np.any(np.abs(q[1:, 0] - q[1:, 2]) > 1e-3 * np.abs(q[1:, 2]))
