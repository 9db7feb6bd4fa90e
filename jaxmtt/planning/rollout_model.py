"""What the rollout imagines besides the belief: its cameras and its terminal cost.

* :func:`rollout_params`: the fleet as the imagined rollout sees it (``planner.rollout_alpha``).
* :func:`mwtp_penalty`: the authors' multiple weighted trace penalty (MWTP), the terminal cost
  ``planner.terminal = "mwtp"``.
* :func:`search_window`, :func:`look_window`, :func:`search_reward`: the undetected-target map
  the rollout imagines (the planning agent's window of cells, every imagined camera's look,
  the search term; ``docs/search.md``).

All are used by every implementation of the Q-value (reference, fused, tracker fidelity).

MWTP.
The rollout's horizon is short (5 s); a target that no camera sees at its end still costs
uncertainty afterwards, for as long as it takes some agent to get there. The MWTP of the authors'
code (``utils/MonteCarloRollout.py`` and ``utils/nbo.py`` of TianqiLi7398/SMA_NBO; the SMA-NBO
paper, Li, Krakow & Gopalswamy, IROS 2022) charges that cost at the end of the horizon:

1. the candidates are the tracks whose sampled target position ``y_t`` at the end of the horizon
   is valid, not occluded and outside every agent's field of view;
2. in decreasing order of their position-covariance trace ``tr(P_pos,t)``, each is given to the
   agent ``k`` with the smallest ``|y_t - p_k| + D_k``, where ``D_k`` is the distance already
   given to agent ``k`` (an agent that must first fly to another target is farther away);
3. the penalty grows by ``gamma * |y_t - p_k| * tr(P_pos,t)`` and ``D_k`` by ``|y_t - p_k|``.

Their two published versions differ in small ways (the MCR version gives each agent at most one
target; the NBO version indexes the traces by the unsorted position and tests ``D_k`` of the last
agent of its loop); this is the algorithm both describe, with the ``D_k`` rule of the NBO version.

:func:`mwtp_penalty` is written once on arrays with any trailing batch shape: the reference
implementation calls it for one sample (batch shape ``()``), the fused kernel for the whole
``(candidate x sample)`` batch at once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp

from jaxmtt.search.map import look_cells, search_cost_weight

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

    from jaxmtt.config import Scenario
    from jaxmtt.fleet import FleetParams
    from jaxmtt.planning.belief import PlanInputs
    from jaxmtt.search.map import PlanWindow


def rollout_params(params: FleetParams, scenario: Scenario) -> FleetParams:
    """The fleet as the rollout imagines it.

    With ``planner.rollout_alpha = "cancel"`` every imagined camera has ``alpha = 1``: the
    authors' rollout adds ``alpha_i R_i^-1`` with ``R_i = alpha_i R_0``, so ``alpha`` cancels.
    """
    if scenario.planner.rollout_alpha == "cancel":
        cams = params.cams._replace(alpha=jnp.ones_like(params.cams.alpha))
        return params._replace(cams=cams)
    return params


def mwtp_penalty(
    yx: Float[Array, "T ..."],
    yy: Float[Array, "T ..."],
    visible: Bool[Array, "T ..."],
    trace: Float[Array, "T ..."],
    px: Float[Array, "n ..."],
    py: Float[Array, "n ..."],
    half_fov: Float[Array, " n"],
    gamma: float | Float[Array, ""],
    *,
    unseen: Float[Array, "T ..."] | None = None,
) -> Float[Array, "..."]:
    """The MWTP of the module docstring for every batch element.

    Args:
        yx: Sampled target x at the end of the horizon, tracks first.
        yy: Sampled target y.
        visible: The track is valid and its sampled target is not occluded.
        trace: ``tr(P_pos)`` of each track at the end of the horizon.
        px: Agent x at the end of the horizon, agents first.
        py: Agent y.
        half_fov: Half the side of each agent's square field of view ``[n]``.
        gamma: Weight of the penalty.
        unseen: The soft Q-value's weight of "in no FoV" (``jaxmtt.planning.soft``): each
            penalty term is weighted by it (the order and the assignment stay the hard rule's);
            None: the hard test.

    Returns:
        The penalty (>= 0), with the trailing batch shape.
    """
    T, n = yx.shape[0], px.shape[0]
    extra = (1,) * (yx.ndim - 1)
    half = jnp.reshape(half_fov, (n, *extra))
    seen = jnp.zeros(yx.shape, bool)
    for i in range(n):
        seen = seen | ((jnp.abs(yx - px[i]) <= half[i]) & (jnp.abs(yy - py[i]) <= half[i]))
    cand = visible & ~seen
    # decreasing trace among the candidates (stable: lower slot first on ties), others last
    order = jnp.argsort(jnp.where(cand, -trace, jnp.inf), axis=0, stable=True)
    agents = jnp.reshape(jnp.arange(n), (n, *extra))
    given = jnp.zeros(px.shape, px.dtype)
    penalty = jnp.zeros(yx.shape[1:], yx.dtype)
    for r in range(T):
        idx = order[r][None]

        def pick(a, idx=idx):
            return jnp.take_along_axis(a, idx, axis=0)[0]

        x, y, tr, ok = pick(yx), pick(yy), pick(trace), pick(cand)
        dist = jnp.sqrt((x - px) ** 2 + (y - py) ** 2)  # [n, ...]
        k = jnp.argmin(dist + given, axis=0)
        mine = agents == k[None]
        d_k = jnp.sum(jnp.where(mine, dist, 0.0), axis=0)
        if unseen is None:
            penalty = penalty + jnp.where(ok, gamma * d_k * tr, 0.0)
        else:
            w = jnp.where(pick(visible), pick(unseen), 0.0)
            penalty = penalty + w * gamma * d_k * tr
        given = given + jnp.where(mine & ok[None], dist, 0.0)
    return penalty


def reads_map(scenario: Scenario) -> bool:
    """Whether the rollouts read the undetected-target map (map search or the search term)."""
    pl = scenario.planner
    return pl.search == "map" or pl.search_reward != "none"


def search_window(inputs: PlanInputs, scenario: Scenario) -> PlanWindow | None:
    """The map window of a rollout, or ``None`` when the planner reads no map.

    Raises:
        ValueError: ``planner.search = "map"`` or a search term without ``inputs.window``.
    """
    pl = scenario.planner
    if not reads_map(scenario):
        return None
    if inputs.window is None:
        raise ValueError(
            f'planner.search = "{pl.search}" and planner.search_reward = "{pl.search_reward}" '
            "need the undetected-target map: PlanInputs.window is None (build it with "
            "jaxmtt.search.map.plan_window; the policies do)"
        )
    return inputs.window


def look_window(
    smass: Float[Array, " C"], win: PlanWindow, pos: Float[Array, "n 2"], fov: Float[Array, " n"]
) -> Float[Array, " C"]:
    """Every imagined camera's look at the window, in agent order (:func:`look_cells`)."""
    for i in range(pos.shape[0]):
        smass = look_cells(
            smass, win.cx, win.cy, win.open, win.wx, win.wy, pos[i, 0], pos[i, 1], fov[i], win.p_d
        )
    return smass


def search_reward(mass0, mass, cutoff) -> Float[Array, "..."]:
    """The search term of one imagined step, up to a constant: ``(c^2 / 2) sum_C (m0 - m)``.

    GOSPA's cost of the undetected targets is ``-(c^2 / 2) sum_cells lambda``; every candidate
    shares ``-(c^2 / 2) sum m0``, so the term is the cost the step's looks have removed (the
    detected mass, weighted). Sums over the leading (cell) axis.
    """
    return search_cost_weight(cutoff) * jnp.sum(mass0 - mass, axis=0)
