"""Decision functions of the fleet: ``decide(key, state, params) -> velocities[n, 2]``.

Each policy is built from a scenario by :func:`make_policy` and is a pure function, jitted by the
caller (the closed loop jits a whole trial around it; ``jax.jit(make_policy(name, scenario))``
jits one decision).

* ``base`` — the paper's base policy for every agent.
* ``agent-by-agent`` — the paper's Algorithm 1: start from the base policy, then for each agent in
  turn (index order) maximise the Q-value over its own 2-D action by Differential Evolution, the
  others fixed (those already decided at their new values). Each agent plans on its own
  post-consensus tracks with its own samples. The agent's base action is a member of the initial
  population and the best member is kept, so on the same samples the decision's Q is never below
  that of the actions it started from.
* ``greedy`` — agent-by-agent with horizon 1 (the paper's greedy baseline).
* ``all-at-once`` — one DE over the 2n-dimensional joint action on one belief (centralised:
  agent 0's post-consensus tracks), seeded with the joint base action; the population is
  ``planner.all_at_once_population_per_dim * 2n`` (scaled with the dimension).
* ``independent`` — the dec-POMDP scheme: every agent runs ``all-at-once`` on its own belief and
  flies its own part.
* ``nbo-agent-by-agent``, ``nbo-all-at-once``, ``nbo-independent`` — the same three schemes with
  nominal belief-state optimisation (:mod:`jaxmtt.planning.nbo`): one nominal trajectory instead
  of the samples, and the whole horizon's actions as the decision variable.

Actions are optimised in polar form (speed in ``[0, v_max]``, heading in a ``2 pi`` box centred on
the base-policy heading, see ``docs/de.md``).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from functools import partial
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxmtt.fleet import FleetParams, FleetState, Policy
from jaxmtt.numbers import replace
from jaxmtt.planning import de, nbo, optimize
from jaxmtt.planning.base_policy import (
    base_policy,
    coverage_velocity,
    info_traces,
    lawnmower_velocity,
)
from jaxmtt.planning.belief import Belief, belief_from_table
from jaxmtt.planning.qvalue import PlanInputs, RewardFn, draw_samples, q_values_from_samples
from jaxmtt.planning.rollout_model import reads_map
from jaxmtt.search.map import PlanWindow, cell_centres, plan_window
from jaxmtt.types import CONFIRMED

if TYPE_CHECKING:
    from jaxtyping import Array, Float, Int

    from jaxmtt.config import Scenario


def base_policy_decide(scenario: Scenario) -> Policy:
    """The paper's base policy for every agent, on its own post-consensus tracks.

    With ``planner.search = "uncertain"`` an agent with no track within ``d0`` flies toward the
    most uncertain track of its picture; with ``planner.coverage = "bounce"`` or
    ``"lawnmower"`` an agent with no track at all flies that coverage pattern
    (``jaxmtt.planning.base_policy``).
    """
    pl = scenario.planner
    period = scenario.sim.period
    n = len(scenario.agents)

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        del key
        rule = partial(base_policy, period=period, sign=pl.base_policy_sign, search=pl.search)
        if pl.search == "map":
            cells = map_cells(state, params)
            u = jax.vmap(
                lambda p, t, v0, d0, det: rule(p, t, v0=v0, d0=d0, cells=(*cells[:2], det))
            )(state.agents.pos, state.tables, params.v0, params.d0, cells[2])
            return u
        u = jax.vmap(rule)(state.agents.pos, state.tables, v0=params.v0, d0=params.d0)
        if pl.coverage == "hover":
            return u
        if pl.coverage == "lawnmower":
            sweep = lawnmower_sweep(state, params, period)
        else:
            heading0 = jnp.pi / 4 + 2 * jnp.pi * jnp.arange(n, dtype=u.dtype) / n
            sweep = jax.vmap(
                partial(coverage_velocity, bounds=params.bounds, period=period),
                in_axes=(0, 0, 0, 0),
            )(state.agents.pos, state.agents.vel, heading0, params.cams.fov, v0=params.v0)
        none = ~jnp.any(state.tables.status == CONFIRMED, axis=-1)
        return jnp.where(none[:, None], sweep, u)

    return decide


def lawnmower_sweep(state: FleetState, params: FleetParams, period: float) -> Array:
    """Every agent's lawnmower velocity ``[n, 2]`` over its own region (``params.regions``).

    :func:`jaxmtt.planning.base_policy.lawnmower_velocity`; without regions
    (``params.regions`` None) every agent sweeps the whole map.
    """
    n = state.agents.pos.shape[0]
    regions = params.regions
    if regions is None:
        regions = jnp.broadcast_to(params.bounds, (n, 4))
    return jax.vmap(partial(lawnmower_velocity, period=period))(
        state.agents.pos, regions, params.cams.fov, v0=params.v0
    )


def lawnmower_decide(scenario: Scenario) -> Policy:
    """The classical search baseline: every agent sweeps its own region, whatever it tracks.

    The pure lawnmower (boustrophedon) sweep of ``planner.coverage = "lawnmower"``
    (:func:`jaxmtt.planning.base_policy.lawnmower_velocity`, the regions of
    :func:`jaxmtt.fleet.sweep_regions`) for every agent at every decision: tracks are kept
    by the trackers and the consensus but never steer the flight. Not a built-in name (it
    would join every list of built-in policies: the command line's, the benchmarks', the
    reports' order); give it as ``--policy jaxmtt.planning.policies:lawnmower_decide``.
    """
    period = scenario.sim.period

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        del key
        return lawnmower_sweep(state, params, period)

    return decide


def map_cells(state: FleetState, params: FleetParams) -> tuple[Array, Array, Array]:
    """Every cell of the map: centres ``x [G]``, ``y [G]`` and each agent's detectable mass.

    ``detectable [n, G] = lambda * open`` (the mass a look can find), cells in row-major
    order.
    """
    grid = params.search
    cx, cy = cell_centres(grid)
    gy, gx = grid.open.shape
    X = jnp.broadcast_to(cx[None, :], (gy, gx)).ravel()
    Y = jnp.broadcast_to(cy[:, None], (gy, gx)).ravel()
    det = (state.search * grid.open[None]).reshape(state.search.shape[0], -1)
    return X, Y, det


def planning_belief(table, max_tracks: int, *, near: jax.Array | None = None) -> Belief:
    """The CONFIRMED tracks of a table, compacted into ``max_tracks`` slots.

    Confirmed tracks come first; if there are more than ``max_tracks``, the ones with the
    largest information (most certain, least worth planning for) are dropped, or with ``near``
    (a position ``[2]``: ``planner.belief_select = "near"``) the ones farthest from it.
    """
    b = belief_from_table(table)
    if near is None:
        rank = info_traces(table)
    else:
        d = b.mean[:, :2] - near
        rank = jnp.sum(d * d, axis=-1)
    key = jnp.where(b.valid, rank, jnp.inf)
    order = jnp.argsort(key, stable=True)[:max_tracks]
    return Belief(b.mean[order], b.cov[order], b.valid[order])


def agent_belief(state: FleetState, scenario: Scenario, agent) -> Belief:
    """Agent ``agent``'s planning belief (:func:`planning_belief` of its post-consensus table).

    At most ``planner.belief_tracks`` confirmed tracks, chosen by ``planner.belief_select``.
    """
    pl = scenario.planner
    table = jax.tree.map(lambda a: a[agent], state.tables)
    near = state.agents.pos[agent] if pl.belief_select == "near" else None
    return planning_belief(table, pl.belief_tracks, near=near)


def agent_window(
    state: FleetState, params: FleetParams, scenario: Scenario, agent, centres
) -> PlanWindow | None:
    """Agent ``agent``'s map window around ``centres [k, 2]`` (None when no rollout reads it).

    :func:`jaxmtt.search.map.plan_window` of the agent's own map with ``search.plan_cells``.
    """
    if not reads_map(scenario):
        return None
    return plan_window(state.search[agent], params.search, centres, scenario.search.plan_cells)


def plan_inputs(
    state: FleetState, params: FleetParams, scenario: Scenario, agent: int = 0
) -> PlanInputs:
    """The inputs of agent ``agent``'s Q-value at a decision, as the rollout policies build them.

    Its planning belief (:func:`planning_belief` of its post-consensus table, at most
    ``planner.belief_tracks`` confirmed tracks), every agent's position and the fleet
    parameters, and its map's window around every agent (when the rollouts read the map).
    ``all-at-once`` plans on agent 0's.
    """
    window = agent_window(state, params, scenario, agent, state.agents.pos)
    return PlanInputs(agent_belief(state, scenario, agent), state.agents.pos, params, window)


def _heading_of(v):
    return jnp.arctan2(v[..., 1], v[..., 0])


def agent_turn(key, state, params, scenario, u, i, *, reward: RewardFn | None = None):
    """Agent ``i``'s turn of Algorithm 1: the best action of its own, the others' ``u`` fixed.

    The samples (and the tracker fidelity's scans) are drawn from ``fold_in(key, i)``'s first
    half, the optimiser (``planner.optimizer``, :func:`jaxmtt.planning.optimize.maximize`) uses
    its second: two optimisers given the same key plan on the same samples.

    Returns:
        ``(u, q_before, q_after)``: ``u`` with row ``i`` set to the chosen action, and the
        Q-value (on agent ``i``'s belief and samples) of the joint action before and after.
    """
    pl = scenario.planner
    n = u.shape[0]
    settings = de.planner_settings(pl, pl.population)
    m = pl.local_agents if 0 < pl.local_agents < n else 0  # 0: the whole fleet
    k_samples, k_de = jax.random.split(jax.random.fold_in(key, i))
    belief = agent_belief(state, scenario, i)
    window = agent_window(state, params, scenario, i, state.agents.pos[i][None])
    inputs = PlanInputs(belief, state.agents.pos, params, window)
    trajs, scan_keys = draw_samples(k_samples, belief, scenario)
    center = _heading_of(u[i])
    lower, upper = de.polar_bounds(params.v_max[i], 1, heading_center=center)
    if m:  # the local fleet: agent i (local index 0) and its m - 1 nearest
        idx = local_fleet(state.agents.pos, i, m)
        inputs, u_fixed, me = local_inputs(inputs, idx), u[idx], 0
    else:
        u_fixed, me = u, i

    def values(v, soft=None):  # v [P, 1, 2]: agent i's candidates
        U = jnp.broadcast_to(u_fixed, (v.shape[0], *u_fixed.shape)).at[:, me, :].set(v[:, 0])
        return q_values_from_samples(
            trajs, scan_keys, inputs, U, scenario, reward=reward, soft=soft
        )

    seed = de.velocity_to_polar(u[i][None], heading_center=center)[None, :]
    # the seed's Q comes from the optimiser's own evaluation of its starts: the Q-value
    # kernel is traced and compiled once per decision (twice with a gradient phase)
    flown = state.agents.vel[i][None, None]  # the gradient's extra start
    r = optimize.maximize(k_de, values, lower, upper, settings, scenario, seeds=seed, extra=flown)
    return u.at[i].set(r.best_v[0]), r.seed_f[0], r.best_f


def optimise_agents(key, state, params, scenario, base_u, *, reward: RewardFn | None = None):
    """Algorithm 1: optimise each agent's action in turn (:func:`agent_turn`), the others fixed.

    ``reward``: a custom planner reward (:data:`jaxmtt.planning.qvalue.RewardFn`) instead of
    ``planner.reward``.

    Returns:
        ``(u, q_before, q_after)``: the joint action, and for each agent ``i`` the Q-value (on
        agent ``i``'s belief and samples) of the joint action before and after its turn.
        ``q_after >= q_before`` because the action before the turn is a start (DE's seed) and
        the best candidate is kept.
    """
    n = base_u.shape[0]

    # A lax.scan over the agents (not a Python loop): the Q-value and the optimiser are traced
    # and compiled once, whatever the number of agents.
    def turn(u, i):
        u, q0, q1 = agent_turn(key, state, params, scenario, u, i, reward=reward)
        return u, (q0, q1)

    u, (q_before, q_after) = jax.lax.scan(turn, base_u, jnp.arange(n))
    return u, q_before, q_after


def _base_actions(scenario, state, params):
    return base_policy_decide(scenario)(None, state, params)


def local_fleet(pos: Float[Array, "n 2"], agent, m: int) -> Int[Array, " m"]:
    """Indices of agent ``agent`` and its ``m - 1`` nearest agents, ``agent`` first.

    Nearest by distance, ties by lower index (``planner.local_agents``).
    """
    n = pos.shape[0]
    d = pos - pos[agent]
    d2 = jnp.sum(d * d, axis=-1)
    idx = jnp.arange(n)
    order = jnp.lexsort((idx, d2, idx != agent))
    return order[:m]


def local_inputs(inputs: PlanInputs, idx: Int[Array, " m"]) -> PlanInputs:
    """``inputs`` for the sub-fleet ``idx``: its positions and per-agent parameters."""
    p = inputs.params
    params = p._replace(
        cams=jax.tree.map(lambda a: a[idx], p.cams),
        v_max=p.v_max[idx],
        v0=p.v0[idx],
        d0=p.d0[idx],
        regions=None if p.regions is None else p.regions[idx],
    )
    return PlanInputs(inputs.belief, inputs.agent_pos[idx], params, inputs.window)


def agent_by_agent_decide(
    scenario: Scenario, *, horizon: int | None = None, reward: RewardFn | None = None
) -> Policy:
    """The paper's agent-by-agent rollout (Algorithm 1), horizon ``planner.horizon``.

    Args:
        scenario: The scenario (static).
        horizon: Override of ``planner.horizon`` (1: the greedy baseline).
        reward: A custom reward of one imagined step (:data:`jaxmtt.planning.qvalue.RewardFn`)
            instead of ``planner.reward``; it runs on the reference Q-value (slower than the
            fused kernel of the built-in rewards). See ``docs/extending.md``.
    """
    sc = scenario
    if horizon is not None:
        # Unvalidated replace: the scenario's numbers may be arrays (jaxmtt.numbers).
        sc = replace(scenario, planner=replace(scenario.planner, horizon=horizon))

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        base_u = _base_actions(sc, state, params)
        return optimise_agents(key, state, params, sc, base_u, reward=reward)[0]

    return decide


def greedy_decide(scenario: Scenario) -> Policy:
    """The paper's greedy baseline: agent-by-agent with horizon 1."""
    return agent_by_agent_decide(scenario, horizon=1)


def all_at_once_decide(scenario: Scenario, *, reward: RewardFn | None = None) -> Policy:
    """Centralised rollout: one DE over the joint action of all agents, on agent 0's belief.

    ``reward``: as in :func:`agent_by_agent_decide`.
    """
    pl = scenario.planner
    n = len(scenario.agents)
    population = pl.all_at_once_population_per_dim * 2 * n
    settings = de.planner_settings(scenario.planner, population)

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        return optimise_joint(key, state, params)[0]

    def optimise_joint(key: jax.Array, state: FleetState, params: FleetParams, agent=0):
        base_u = _base_actions(scenario, state, params)
        k_samples, k_de = jax.random.split(key)
        inputs = plan_inputs(state, params, scenario, agent)
        trajs, scan_keys = draw_samples(k_samples, inputs.belief, scenario)
        center = _heading_of(base_u)
        lower, upper = de.polar_bounds(params.v_max, n, heading_center=center)

        def values(v, soft=None):
            return q_values_from_samples(
                trajs, scan_keys, inputs, v, scenario, reward=reward, soft=soft
            )

        seed = de.velocity_to_polar(base_u, heading_center=center)[None, :]
        flown = state.agents.vel[None]
        r = optimize.maximize(
            k_de, values, lower, upper, settings, scenario, seeds=seed, extra=flown
        )
        return r.best_v, r.seed_f[0], r.best_f

    decide.optimise = optimise_joint  # (u, q_base, q_best) for tests and diagnostics
    return decide


def independent_decide(scenario: Scenario, *, reward: RewardFn | None = None) -> Policy:
    """The dec-POMDP scheme with MCR: every agent optimises the joint first action alone.

    Agent ``i`` runs the all-at-once DE (population ``all_at_once_population_per_dim * 2n``) on
    its own post-consensus belief and its own samples (the others' base actions imagined from
    its own picture too), and flies its own part of the result; no agent knows what the others
    chose. ``n`` joint optimisations per decision (a ``lax.scan``
    over the agents: one compiled Q-value kernel).
    """
    joint = all_at_once_decide(scenario, reward=reward).optimise

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        n = state.agents.pos.shape[0]

        def turn(_, i):
            u = joint(jax.random.fold_in(key, i), as_seen_by(state, i), params, agent=i)[0]
            return None, u[i]

        return jax.lax.scan(turn, None, jnp.arange(n))[1]

    return decide


def as_seen_by(state: FleetState, i) -> FleetState:
    """The fleet as agent ``i`` pictures it: every agent holding ``i``'s tracks (dec-POMDP).

    The base actions it imagines for the others come from its own picture.
    """
    own = jax.tree.map(lambda a: jnp.broadcast_to(a[i], a.shape), state.tables)
    return state._replace(tables=own)


def _planning_beliefs(state: FleetState, scenario: Scenario) -> Belief:
    """Every agent's planning belief (:func:`agent_belief`), stacked ``[n, ...]``."""
    n = state.agents.pos.shape[0]
    return jax.vmap(lambda i: agent_belief(state, scenario, i))(jnp.arange(n))


def nbo_agent_by_agent_decide(scenario: Scenario, *, reward: RewardFn | None = None) -> Policy:
    """Sequential NBO (SMA-NBO): each agent in turn plans its whole horizon, given the intents.

    Agent ``i`` (index order) optimises its ``N``-period plan on its own belief's nominal
    trajectory; agents before it fly their chosen plans, agents after it their base action now
    and the base policy after (:func:`jaxmtt.planning.nbo.optimise_sequential`). The team flies
    the plans' first period.
    """

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        base_u = _base_actions(scenario, state, params)
        beliefs = _planning_beliefs(state, scenario)
        inputs = PlanInputs(jax.tree.map(lambda a: a[0], beliefs), state.agents.pos, params)
        windows = None
        if reads_map(scenario):
            n = state.agents.pos.shape[0]
            windows = jax.vmap(
                lambda i: agent_window(state, params, scenario, i, state.agents.pos[i][None])
            )(jnp.arange(n))
        res = nbo.optimise_sequential(
            key, beliefs, inputs, base_u, scenario, reward=reward, windows=windows
        )
        return res.plan[0]

    return decide


def nbo_all_at_once_decide(scenario: Scenario, *, reward: RewardFn | None = None) -> Policy:
    """Centralised NBO: one DE over the team's whole plan on agent 0's belief."""

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        base_u = _base_actions(scenario, state, params)
        inputs = plan_inputs(state, params, scenario, agent=0)
        return nbo.optimise_joint(key, inputs, base_u, scenario, reward=reward).plan[0]

    return decide


def nbo_independent_decide(scenario: Scenario, *, reward: RewardFn | None = None) -> Policy:
    """The dec-POMDP scheme with NBO: every agent plans the whole team on its own belief.

    Agent ``i`` runs the centralised NBO on its own planning belief and flies its own part of
    the first period (``n`` team optimisations per decision, a ``lax.scan`` over the agents).
    """

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        n = state.agents.pos.shape[0]

        def turn(_, i):
            seen = as_seen_by(state, i)
            base_u = _base_actions(scenario, seen, params)
            inputs = plan_inputs(seen, params, scenario, agent=i)
            res = nbo.optimise_joint(
                jax.random.fold_in(key, i), inputs, base_u, scenario, reward=reward
            )
            return None, res.plan[0, i]

        return jax.lax.scan(turn, None, jnp.arange(n))[1]

    return decide


_POLICIES = {
    "base": base_policy_decide,
    "greedy": greedy_decide,
    "agent-by-agent": agent_by_agent_decide,
    "all-at-once": all_at_once_decide,
    "independent": independent_decide,
    "nbo-agent-by-agent": nbo_agent_by_agent_decide,
    "nbo-all-at-once": nbo_all_at_once_decide,
    "nbo-independent": nbo_independent_decide,
}

#: Names accepted by :func:`make_policy` besides registered names and ``module:function`` paths.
POLICY_NAMES = tuple(_POLICIES)

#: Policies added in this process by :func:`register_policy` (name -> function).
_REGISTERED: dict[str, Callable] = {}


def register_policy(name: str, fn: Callable) -> None:
    """Make ``fn`` a policy called ``name`` in this process (``make_policy``, ``run_experiment``).

    ``fn`` is a policy factory ``fn(scenario) -> decide`` or a decision function
    ``decide(key, state, params) -> velocities [n, 2]`` itself (see :func:`resolve_policy`). The
    registry lives in this process only: worker processes (``workers > 1``) do not see it, so
    there give the policy as a ``module:function`` import path instead.

    Raises:
        ValueError: ``name`` is empty, contains a path separator or a comma, or is a built-in
            policy name; ``fn`` is not callable.
    """
    if not name or any(ch in name for ch in "/\\,") or name.strip() != name:
        raise ValueError(f"policy name {name!r}: use a non-empty name without '/', '\\' or ','")
    if name in _POLICIES:
        raise ValueError(f"policy name {name!r} is built in: choose another name")
    if not callable(fn):
        raise ValueError(f"policy {name!r}: {fn!r} is not callable")
    _REGISTERED[name] = fn


def _import_path(name: str) -> Callable:
    """The object named by ``"package.module:attribute"`` (imported)."""
    module, _, attr = name.partition(":")
    if not module or not attr:
        raise ValueError(f"policy {name!r}: an import path is 'package.module:function'")
    try:
        obj = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(
            f"policy {name!r}: cannot import module {module!r} ({exc}); is it on PYTHONPATH?"
        ) from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy {name!r}: module {module!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"policy {name!r}: {attr!r} is not callable")
    return obj


def _is_decision_function(fn: Callable) -> bool:
    """Whether ``fn`` takes ``(key, state, params)`` (else it is a factory of ``(scenario)``)."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    positional = [
        p
        for p in sig.parameters.values()
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty
    ]
    return len(positional) >= 3


def resolve_policy(name: str) -> Callable:
    """The function behind a policy name: built in, registered, or ``module:function``.

    A custom policy is either

    * a **decision function** ``decide(key, state, params) -> velocities [n, 2]`` (three
      required positional parameters): ``key`` a PRNG key, ``state`` the
      :class:`~jaxmtt.fleet.FleetState` at the start of the epoch, ``params`` the
      :class:`~jaxmtt.fleet.FleetParams`; the velocities are clipped to ``v_max``; or
    * a **factory** ``make(scenario) -> decide`` (one required parameter), called once per
      scenario, for policies that need the configuration.

    Both are traced inside the jitted trial (pure JAX, no Python side effects per epoch).

    Raises:
        ValueError: An unknown name, or an import path that does not resolve.
    """
    if name in _POLICIES:
        return _POLICIES[name]
    if name in _REGISTERED:
        return _REGISTERED[name]
    if ":" in name:
        return _import_path(name)
    raise ValueError(
        f"policy = {name!r} is not known: choose from {list(POLICY_NAMES)}"
        + (f", the registered {sorted(_REGISTERED)}" if _REGISTERED else "")
        + ", or give a custom one as 'package.module:function' (docs/extending.md)"
    )


def make_policy(name: str, scenario: Scenario) -> Policy:
    """The decision function called ``name`` for ``scenario``.

    ``name`` is a built-in policy (:data:`POLICY_NAMES`), a name given to
    :func:`register_policy`, or an import path ``"package.module:function"`` of a decision
    function or factory (:func:`resolve_policy`); results carry the name as given.

    Raises:
        ValueError: For an unknown name (the message lists the known ones), or an import path
            that does not resolve.
    """
    fn = resolve_policy(name)
    if name in _POLICIES:
        return fn(scenario)
    return fn if _is_decision_function(fn) else fn(scenario)
