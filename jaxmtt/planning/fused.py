"""The planner's hot path: the Q-value as element-wise array code (both fidelities).

Same maths as :func:`jaxmtt.planning.qvalue.rollout_reference` (see ``docs/planning.md``), laid
out for speed: every entry of every small matrix is its own array whose **trailing** axis is the
flattened (candidate x sample) batch ``B = P * S``; agents and tracks are leading axes. Symmetric
4x4 matrices are 10 entry arrays, 2x2 inverses and the 4x4 SPD inverse (by 2x2 blocks and a Schur
complement) are closed forms, the paper's ``R^-1 = G diag(1/a, 1/b) G^T / alpha`` is written with
``cos, sin = dx/d, dy/d``, and the consensus is the precomputed ``A = W^L`` applied by broadcasting.
XLA then compiles the whole rollout into a few fused element-wise loops over ``B`` — no batched
tiny matmuls, no LAPACK calls. The horizon's steps are one ``lax.scan`` kept rolled
(see ``_UNROLL``): the loop boundary stops XLA from recomputing the step's producers in every
consumer; the per-agent path carries the beliefs before consensus for the same reason.

A test checks that this equals the reference implementation and an independent numpy reference.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from jaxmtt.consensus.graph import consensus_power, weights_from_degrees, within_range
from jaxmtt.models.motion import ncv_predict_cov_entries, ncv_predict_mean_entries, speed_scale
from jaxmtt.planning.base_policy import base_velocity_entries, choose_cell, choose_track
from jaxmtt.planning.belief import rollout_steps, step_model
from jaxmtt.planning.imagined import draw_scans, imagined_scan, imagined_update, scan_model
from jaxmtt.planning.rollout_model import (
    mwtp_penalty,
    rollout_params,
    search_reward,
    search_window,
)
from jaxmtt.planning.soft import (
    Soft,
    choice_weights,
    log_within,
    safe_log,
    safe_norm,
    soft_square,
)
from jaxmtt.search.map import look_cells
from jaxmtt.sensors.camera import fov_entries, noise_inv_entries
from jaxmtt.utils.linalg import (
    Mat2,
    Sym2,
    Sym4,
    axis_sum,
    full2,
    gain_step,
    inv_sym4,
    matvec_sym4,
    mul2,
    sym4_from_dense,
    sym4_sub,
    sym_part2,
    trace_inv_sym4,
    transpose2,
)
from jaxmtt.world.occlusion import edge_crossing, in_circles, in_rect

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

    from jaxmtt.config import Scenario
    from jaxmtt.planning.belief import PlanInputs


#: The horizon's steps run as a ``lax.scan`` that is NOT unrolled: the loop boundary
#: makes XLA materialise the step's state. Unrolled, XLA CPU fuses every step's outputs into its
#: consumers and recomputes shared producers (the whole update chain, broadcast over agents) in
#: each of them: 3.4x slower for the shared path at the paper's settings (2.3 vs 8.1 ms).
_UNROLL = 1


def _entries(Qn, dtype):
    """The distinct entries ``(Q_xx, Q_xv, Q_vv)`` of the NCV noise.

    Python floats for a numpy ``Qn`` (a plain scenario), 0-d arrays of ``dtype`` when ``dt`` is
    data (:mod:`jaxmtt.numbers`).
    """
    if isinstance(Qn, np.ndarray):
        return float(Qn[0, 0]), float(Qn[0, 2]), float(Qn[2, 2])
    return tuple(jnp.asarray(Qn[i, j], dtype) for i, j in ((0, 0), (0, 2), (2, 2)))


def _map(f, *trees):
    return jax.tree.map(f, *trees)


def q_values_fused(
    trajs: Float[Array, "S N1 T 4"],
    inputs: PlanInputs,
    first_actions: Float[Array, "P n 2"],
    scenario: Scenario,
) -> Float[Array, " P"]:
    """Q-values of a population of first actions (one-period plans, :func:`plan_values_fused`)."""
    return plan_values_fused(trajs, inputs, first_actions[:, None], None, scenario)


def plan_values_fused(
    trajs: Float[Array, "S N1 T 4"],
    inputs: PlanInputs,
    plans: Float[Array, "P Np n 2"],
    planned: Bool[Array, "Np n"] | None,
    scenario: Scenario,
    scan_keys: Array | None = None,
    soft: Soft | None = None,
) -> Float[Array, " P"]:
    """Values of a population of plans, element-wise layout (both fidelities).

    ``plans [P, Np, n, 2]`` and ``planned [Np, n]`` (None: every agent-period) as in
    :func:`jaxmtt.planning.qvalue.rollout_plan_reference`: MCR's candidates are one-period
    plans, NBO's span the horizon.

    When consensus runs (``L >= 1``) and the communication graph is certainly complete over the
    whole horizon — the largest distance between agents now, plus ``2 tau N max(v_max)`` (how
    much closer or farther two agents can get), is within ``d_c`` — every agent's belief is the
    fleet average after each consensus (``W = 11^T / n`` for both weight rules, ``W^L = W``), and
    since all agents start from the same planning belief they stay identical. The rollout then
    carries ONE belief per track (:func:`_q_shared`), in covariance form with the information
    update by Woodbury (one 2x2 inverse), and one 4x4 inverse per step for the information
    trace. Otherwise it carries one belief per agent and mixes them with ``W^L``
    (:func:`_q_per_agent`). Both give the numbers of the reference implementation.

    With ``planner.rollout_fusion = "central"`` there is one belief by construction (every
    sighting adds its full information to it): the shared path with weight 1 instead of 1/n.

    ``planner.fidelity = "tracker"``: the same two paths with every agent's imagined scans
    associated by JPDA (:mod:`jaxmtt.planning.imagined`); ``scan_keys`` (one per trajectory)
    draw the scans, shared by every candidate.

    ``soft`` (:class:`jaxmtt.planning.soft.Soft`): the smooth Q-value of the gradient optimiser
    (soft FoV, soft base-policy choice, :mod:`jaxmtt.planning.soft`), always of the
    ``information`` fidelity (the tracker fidelity's surrogate); None: the hard Q-value.
    """
    cs, pl = scenario.consensus, scenario.planner
    inputs = inputs._replace(params=rollout_params(inputs.params, scenario))
    acts = (plans, planned)
    tracker = pl.fidelity == "tracker" and soft is None
    if tracker and scan_keys is None:
        raise ValueError("the tracker fidelity needs scan_keys (one key per trajectory)")
    keys = scan_keys if tracker else None
    if pl.rollout_fusion == "central":  # the information fidelity only (checked)
        return _q_shared(trajs, inputs, acts, scenario, weight=1.0, soft=soft)
    if cs.iterations == 0:
        return _q_per_agent(trajs, inputs, acts, scenario, scan_keys=keys, soft=soft)
    tau = scenario.sim.period
    pos = inputs.agent_pos
    d = pos[:, None, :] - pos[None, :, :]
    spread = jnp.sqrt(jnp.max(jnp.sum(d * d, axis=-1)))
    reach = 2.0 * tau * pl.horizon * jnp.max(inputs.params.v_max)
    complete = spread + reach <= cs.comm_range
    n = plans.shape[2]
    return jax.lax.cond(
        complete,
        lambda: _q_shared(trajs, inputs, acts, scenario, weight=1.0 / n, scan_keys=keys, soft=soft),
        lambda: _q_per_agent(trajs, inputs, acts, scenario, scan_keys=keys, soft=soft),
    )


def _setup(trajs, inputs, acts, scenario):
    """Common layout: agents ``[n, B]``, plans ``[Np, n, B]``, sampled positions."""
    plans, planned = acts
    P, n = plans.shape[0], plans.shape[2]
    S = trajs.shape[0]
    B = P * S
    px = jnp.broadcast_to(inputs.agent_pos[:, 0, None], (n, B))
    py = jnp.broadcast_to(inputs.agent_pos[:, 1, None], (n, B))
    ux = jnp.repeat(jnp.transpose(plans[..., 0], (1, 2, 0)), S, axis=-1)
    uy = jnp.repeat(jnp.transpose(plans[..., 1], (1, 2, 0)), S, axis=-1)
    ys = jnp.tile(jnp.transpose(trajs[..., :2], (1, 2, 3, 0)), (1, 1, 1, P))  # [N1, T, 2, B]
    return px, py, (ux, uy, planned), ys


def _base_action(mx, my, tr_om, px, py, valid, params, tau, pl, cells=None, soft=None):
    """Base policy of every agent on track positions/information traces ``[n or 1, T, B]``.

    The rule is :mod:`jaxmtt.planning.base_policy`'s (:func:`choose_track` over the track axis,
    :func:`choose_cell` over the window's cells ``cells = (cx [C, 1], cy [C, 1], detectable
    [C, B])`` for ``planner.search = "map"``, :func:`base_velocity_entries`); here only the
    layout: the chosen track's (cell's) offset picked by a one-hot sum. ``soft``
    (:class:`jaxmtt.planning.soft.Soft`): the soft choice of :func:`_soft_base_action`.
    """
    dx, dy = mx - px[:, None, :], my - py[:, None, :]
    if soft is not None:
        return _soft_base_action(dx, dy, tr_om, valid, params, tau, pl, cells, px, py, soft)
    d0 = params.d0[:, None, None]
    dist = jnp.sqrt(dx * dx + dy * dy)
    if pl.search != "map":
        pick, has = choose_track(dist, tr_om, valid, d0, pl.search, axis=1)  # [n, B]
        sdx, sdy = _pick(dx, pick), _pick(dy, pick)
    else:
        # "uncertain" picks the near track when there is one, else any (map_target_offset)
        pick, has_any = choose_track(dist, tr_om, valid, d0, "uncertain", axis=1)
        has_near = jnp.any(valid & (dist <= d0), axis=1)
        cdx, cdy, has_cell = _cell_offsets(cells, px, py, params.v0, tau)
        to_cell = has_cell & ~has_near
        sdx = jnp.where(to_cell, cdx, _pick(dx, pick))
        sdy = jnp.where(to_cell, cdy, _pick(dy, pick))
        has = has_near | has_cell | has_any
    sd = jnp.sqrt(sdx * sdx + sdy * sdy)
    return base_velocity_entries(sdx, sdy, sd, has, params.v0[:, None], tau, pl.base_policy_sign)


def _soft_base_action(dx, dy, tr_om, valid, params, tau, pl, cells, px, py, soft):
    """The soft base policy (:mod:`jaxmtt.planning.soft`): a weighted mean of base velocities.

    Track ``k`` is within ``d0`` with the soft weight ``near_k = sigmoid((d0 - d_k) / edge)``
    (in log space, :func:`log_within`), the near tracks are chosen by a softmax of ``-log
    tr(Omega)``, and ``none_near = prod_k (1 - near_k)`` is the soft "no track within ``d0``",
    under which ``search = "uncertain"`` takes every valid track, ``"none"`` hovers and
    ``"map"`` flies the softmax of the cells' ``log`` score (or, with no mass, as
    ``"uncertain"``). ``edge, choice -> 0``: :func:`_base_action`'s hard rule.
    """
    v0 = params.v0[:, None, None]
    dist = safe_norm(dx, dy)  # no NaN derivative with an agent on a track
    d0 = params.d0[:, None, None]
    log_near = jnp.where(valid, log_within(dist, d0, soft.edge), -jnp.inf)  # [n, T, B]
    log_far = log_within(-dist, -d0, soft.edge)  # log(1 - near): dist > d0, softly
    none_near = jnp.exp(jnp.sum(jnp.where(valid, log_far, 0.0), axis=1))
    sign = pl.base_policy_sign
    vx, vy = base_velocity_entries(dx, dy, dist, valid, v0, tau, sign)  # toward each track
    score = -safe_log(tr_om)

    def toward(weights):
        return jnp.sum(weights * vx, axis=1), jnp.sum(weights * vy, axis=1)

    near_x, near_y = toward(choice_weights(score, log_near, soft.choice, axis=1))
    if pl.search == "none":
        keep = 1.0 - none_near
        return keep * near_x, keep * near_y
    log_valid = jnp.broadcast_to(jnp.where(valid, 0.0, -jnp.inf), log_near.shape)
    any_x, any_y = toward(choice_weights(score, log_valid, soft.choice, 1))
    if pl.search == "map":
        cx, cy, det = cells
        has_cell = jnp.max(det, axis=0) > 0  # [B]
        out_x, out_y = [], []
        for i in range(px.shape[0]):  # one agent at a time on [C, B] (see _cell_offsets)
            cdx, cdy = cx - px[i][None], cy - py[i][None]
            cd = safe_norm(cdx, cdy)
            w = choice_weights(
                safe_log(det) - jnp.log1p(cd / (params.v0[i] * tau)),
                jnp.where(det > 0, 0.0, -jnp.inf),
                soft.choice,
                axis=0,
            )
            ux, uy = base_velocity_entries(cdx, cdy, cd, det > 0, params.v0[i], tau, sign)
            out_x.append(jnp.sum(w * ux, axis=0))
            out_y.append(jnp.sum(w * uy, axis=0))
        any_x = jnp.where(has_cell, jnp.stack(out_x), any_x)
        any_y = jnp.where(has_cell, jnp.stack(out_y), any_y)
    return (
        (1.0 - none_near) * near_x + none_near * any_x,
        (1.0 - none_near) * near_y + none_near * any_y,
    )


def _cell_offsets(cells, px, py, v0, tau):
    """Every agent's offset to its :func:`choose_cell` cell ``[n, B]`` and whether it has one.

    One agent at a time on ``[C, B]`` arrays (cells leading, reduced over the leading axis; a
    reduce over the middle axis of ``[n, C, B]`` compiles to a slow loop on CPU, 8x here), the
    chosen centre read from the window's ``[C]`` table.
    """
    cx, cy, det = cells
    out_x, out_y, out_has = [], [], []
    for i in range(px.shape[0]):
        c, has = choose_cell(cx - px[i][None], cy - py[i][None], det, v0[i], tau, axis=0)
        out_x.append(jnp.take(cx[:, 0], c) - px[i])
        out_y.append(jnp.take(cy[:, 0], c) - py[i])
        out_has.append(has)
    return jnp.stack(out_x), jnp.stack(out_y), jnp.stack(out_has)


def _pick(x, idx):
    """``x[:, idx]`` per batch member by a one-hot sum over axis 1 (``x [n, K, B]``)."""
    onehot = jnp.arange(x.shape[1])[None, :, None] == idx[:, None, :]
    return jnp.sum(jnp.where(onehot, x, 0.0), axis=1)


def _window_arrays(inputs, scenario):
    """The map window as ``[C, 1]`` columns (or None): centres, open fractions, mass."""
    win = search_window(inputs, scenario)
    if win is None:
        return None
    col = lambda a: a[:, None]  # noqa: E731
    return win, (col(win.cx), col(win.cy), col(win.open), col(win.mass))


def _look_all(smass, cols, win, px, py, fov):
    """Every imagined camera's look at the window ``[C, B]``, in agent order (``look_cells``)."""
    cx, cy, op, _ = cols
    for i in range(px.shape[0]):
        smass = look_cells(
            smass, cx, cy, op, win.wx, win.wy, px[i][None], py[i][None], fov[i], win.p_d
        )
    return smass


def _move(px, py, ax, ay, v_max, tau, soft=None):
    """The imagined move: the command clipped to ``v_max`` (:func:`speed_scale`), ``tau`` long.

    ``soft``: the norm by :func:`jaxmtt.planning.soft.safe_norm` (no NaN derivative at a hover).
    """
    speed = jnp.sqrt(ax * ax + ay * ay) if soft is None else safe_norm(ax, ay)
    scale = speed_scale(speed, v_max)
    return px + tau * ax * scale, py + tau * ay * scale


def _obs_info(yx, yy, px, py, vis, cams, soft=None):
    """Information ``J = H^T R^-1 H`` (entries ``[n, T, B]``) of every agent's sighting.

    ``vis``: the sampled target is valid and not occluded ``[T, B]``. The FoV test and ``R^-1``
    are :mod:`jaxmtt.sensors.camera`'s (:func:`fov_entries`, :func:`noise_inv_entries`,
    ``"bearing"`` form). ``soft``: the sighting weighted by the soft FoV (:func:`soft_square`).
    """
    dx, dy = yx[None] - px[:, None, :], yy[None] - py[:, None, :]
    alpha, r0 = cams.alpha[:, None, None], cams.r0[:, None, None]
    if soft is not None:
        w = soft_square(dx, dy, 0.5 * cams.fov[:, None, None], soft.edge)
        return Sym2(*noise_inv_entries(dx, dy, alpha, r0, seen=vis[None], weight=w))
    seen = vis[None] & fov_entries(dx, dy, cams.fov[:, None, None])
    return Sym2(*noise_inv_entries(dx, dy, alpha, r0, seen=seen))


def _imagined_scans(scan_keys, trajs, n: int, P: int, dtype, scenario, occ):
    """The tracker fidelity's model, its scan draws ``[K, n, ..., B]`` and occlusion test."""
    model = scan_model(scenario)
    K, T = trajs.shape[1] - 1, trajs.shape[2]
    draws = draw_scans(scan_keys, K, n, T, model.clutter_slots, dtype)
    draws = _map(lambda a: jnp.tile(a, (1,) * (a.ndim - 1) + (P,)), draws)  # samples -> B

    def visible_fn(x, y):
        return _visible(occ, x, y)

    return model, draws, visible_fn


def _q_shared(trajs, inputs, acts, scenario, *, weight: float, scan_keys=None, soft=None):
    """One belief per track (complete graph or central fusion, see :func:`q_values_fused`).

    ``weight`` multiplies every agent's sighting information: ``1/n`` for the consensus average,
    1 for central fusion.

    With ``scan_keys`` (the ``tracker`` fidelity, consensus on a complete graph): every agent
    updates the shared predicted belief with its own imagined scan by JPDA
    (:func:`jaxmtt.planning.imagined.imagined_update`), and the consensus average of the
    agents' information (weight ``1/n`` each) is the next shared belief.
    """
    belief, params = inputs.belief, inputs.params
    pl = scenario.planner
    dtype = belief.mean.dtype
    P = acts[0].shape[0]
    S = trajs.shape[0]
    tau = scenario.sim.period
    m, h = rollout_steps(scenario)
    _, Qn = step_model(scenario)
    qa, qb, qc = _entries(Qn, dtype)
    valid = belief.valid[None, :, None]
    # the initial belief does not depend on the batch: [T, 1] until the first observation
    cov = _map(lambda a: a[:, None], sym4_from_dense(belief.cov))
    mean = tuple(belief.mean[:, k, None] for k in range(4))
    px, py, plan, ys = _setup(trajs, inputs, acts, scenario)
    vis = _visible_samples(trajs, params.occ, P) & valid[0][None]  # [K1, T, B]
    v_max = params.v_max[:, None]
    cams = params.cams
    n, T = px.shape[0], trajs.shape[2]
    tracker = scan_keys is not None
    if tracker:
        model, draws, visible_fn = _imagined_scans(
            scan_keys, trajs, n, P, dtype, scenario, params.occ
        )

    def tracker_update(cov, mean, yx, yy, vk, px, py, draw):
        """Every agent's JPDA update of the shared belief, averaged in information form."""
        scan = imagined_scan(yx, yy, vk, px, py, cams, draw, model)
        covn = _map(lambda a: jnp.broadcast_to(a, (n, T, P * S)), cov)
        meann = tuple(jnp.broadcast_to(a, (n, T, P * S)) for a in mean)
        upd = imagined_update(covn, meann, valid, px, py, cams, scan, model, visible_fn)
        om = inv_sym4(upd.cov)
        q = matvec_sym4(om, upd.mean)
        om = _map(lambda e: weight * jnp.sum(e, axis=0), om)
        q = tuple(weight * jnp.sum(e, axis=0) for e in q)
        cov = inv_sym4(om)
        return cov, matvec_sym4(cov, q), om.pp.a + om.pp.d + om.vv.a + om.vv.d

    def prepare(carry, first):
        return None

    def base_of(carry, aux):
        px, py, _, mean, tr_om, _, smass = carry
        cells = None if wcols is None else (wcols[0], wcols[1], smass * wcols[2])
        return _base_action(
            mean[0][None], mean[1][None], tr_om[None], px, py, valid, params, tau, pl, cells, soft
        )

    def advance(carry, aux, yx, yy, vk, ax, ay, draw=None):
        """Move, predict, observe and collect the reward of one imagined step."""
        px, py, cov, mean, tr_om, total, smass = carry
        px, py = _move(px, py, ax, ay, v_max, h, soft)
        if wcols is not None:
            smass = _look_all(smass, wcols, win, px, py, cams.fov)
            if pl.search_reward != "none":
                total = total + search_reward(wcols[3], smass, pl.search_cutoff)
        mean = ncv_predict_mean_entries(*mean, h)
        cov = ncv_predict_cov_entries(cov, h, qa, qb, qc)
        if tracker:
            cov, mean, tr_om = tracker_update(cov, mean, yx, yy, vk, px, py, draw)
        else:
            J = _weighted_obs_info(yx, yy, px, py, vk, cams, weight, soft)
            tr_om = trace_inv_sym4(cov) + J.a + J.d
            cov, mean = _woodbury_update(cov, mean, J, yx, yy)
        if pl.reward == "info_trace":
            per = tr_om
        else:
            per = -(cov.pp.a + cov.pp.d)
        total = total + jnp.sum(jnp.where(valid[0], per, 0.0), axis=0)
        return (px, py, cov, mean, tr_om, total, smass)

    tr_om = jnp.zeros(cov.pp.a.shape, dtype)  # read by base_of at step 0 only (discarded)
    win, wcols = _window_arrays(inputs, scenario) or (None, None)
    smass = None if wcols is None else wcols[3]
    carry = (px, py, cov, mean, tr_om, jnp.zeros((P * S,), dtype), smass)
    carry = _map(lambda a: jnp.broadcast_to(a, (*a.shape[:-1], P * S)), carry)
    fns = (prepare, base_of, advance)
    carry = _horizon(carry, ys, vis, plan, m, fns, draws if tracker else None)
    px, py, cov, _, _, total, _ = carry
    total = total - _terminal(ys[-1], vis[-1], cov.pp.a + cov.pp.d, px, py, params, pl, soft)
    return jnp.mean(total.reshape(P, S), axis=1)


def _horizon(carry, ys, vis, plan, m: int, fns, extra=None):
    """The ``K`` imagined steps: ``advance`` with the plan's actions, the base policy's elsewhere.

    ``plan = (ux, uy, planned)``: the candidates' velocities ``[Np, n, B]`` for the first ``Np``
    control periods and which agent-periods follow them (``[Np, n]``; None: all). ``fns =
    (prepare, base_of, advance)``: ``aux = prepare(carry, first)`` (what a step needs first, e.g.
    the consensus of the previous step; ``first`` is true at step 0), ``base_of(carry, aux)`` the
    base action, and ``advance(carry, aux, yx, yy, vk, ax, ay)`` one step. ``m = 1``: one step
    per control period, the action chosen at every step. ``m > 1``: the action is chosen at the
    start of each period and held for its ``m`` steps.

    ONE rolled ``lax.scan`` over all ``K`` steps (``_UNROLL``), the first included: the step is
    traced and compiled once (a separate first step doubled the kernel's compile time). The base
    action is computed at every step, also where the plan overrides it (a few percent of a step).
    An MCR population (one period, every agent planned) keeps its candidates out of the loop's
    inputs: step 0 flies them, every later period the base policy.

    ``extra``: more per-step inputs (a pytree with a leading axis of the ``K`` steps, e.g. the
    tracker fidelity's scan draws), passed to ``advance`` as its last argument.
    """
    prepare, base_of, advance = fns
    ux, uy, planned = plan
    n_plan = ux.shape[0]
    K = ys.shape[0] - 1
    first = jnp.arange(K) == 0
    steps = np.arange(K)
    if n_plan == 1 and planned is None:
        ux, uy = ux[0], uy[0]
        xs = (ys[1:, :, 0], ys[1:, :, 1], vis[1:], first)

        def choose(x, bx, by):
            return jnp.where(x[3], ux, bx), jnp.where(x[3], uy, by)

    else:
        idx = np.minimum(steps // m, n_plan - 1)
        in_plan = jnp.asarray(steps // m < n_plan)[:, None]
        use = in_plan if planned is None else in_plan & jnp.asarray(planned)[idx]
        xs = (ys[1:, :, 0], ys[1:, :, 1], vis[1:], first, ux[idx], uy[idx], use[..., None])

        def choose(x, bx, by):
            return jnp.where(x[6], x[4], bx), jnp.where(x[6], x[5], by)

    more = () if extra is None else (extra,)
    xs = (*xs, *more)

    def last(x):
        return (x[-1],) if more else ()

    if m == 1:

        def step(c, x):
            aux = prepare(c, x[3])
            ax, ay = choose(x, *base_of(c, aux))
            return advance(c, aux, x[0], x[1], x[2], ax, ay, *last(x)), None

        return jax.lax.scan(step, carry, xs, unroll=_UNROLL)[0]
    start = jnp.asarray(steps % m == 0)  # the step starts a control period

    def held(c, x):
        state, (hx, hy) = c
        x, new = x
        aux = prepare(state, x[3])
        cx, cy = choose(x, *base_of(state, aux))
        ax, ay = jnp.where(new, cx, hx), jnp.where(new, cy, hy)
        return (advance(state, aux, x[0], x[1], x[2], ax, ay, *last(x)), (ax, ay)), None

    shape = carry[0].shape
    hold = (jnp.zeros(shape, carry[0].dtype), jnp.zeros(shape, carry[0].dtype))
    return jax.lax.scan(held, (carry, hold), (xs, start), unroll=_UNROLL)[0][0]


def _terminal(y, vis, pos_trace, px, py, params, pl, soft=None):
    """``planner.terminal`` at the end of the horizon, ``[B]`` (``y [T, 2, B]``).

    ``soft``: the MWTP's "not in any FoV" as the soft ``prod_i (1 - soft_square_i)``.
    """
    if pl.terminal == "none":
        return 0.0
    half = 0.5 * params.cams.fov
    unseen = None
    if soft is not None:
        unseen = jnp.ones(y[:, 0].shape, y.dtype)
        for i in range(px.shape[0]):
            unseen = unseen * (
                1.0 - soft_square(y[:, 0] - px[i], y[:, 1] - py[i], half[i], soft.edge)
            )
    return mwtp_penalty(
        y[:, 0], y[:, 1], vis, pos_trace, px, py, half, pl.mwtp_gamma, unseen=unseen
    )


def _woodbury_update(cov: Sym4, mean, J: Sym2, yx, yy):
    """Information update ``Omega += H^T J H`` in covariance form (one 2x2 inverse).

    ``P+ = P - P H^T J (I + P_pp J)^-1 H P`` and ``x+ = x + P- H^T J (I + P_pp J)^-1 (y - x_pos)``.
    """
    M = Mat2(
        1.0 + cov.pp.a * J.a + cov.pp.b * J.b,
        cov.pp.a * J.b + cov.pp.b * J.d,
        cov.pp.b * J.a + cov.pp.d * J.b,
        1.0 + cov.pp.b * J.b + cov.pp.d * J.d,
    )
    r = 1.0 / (M.a * M.d - M.b * M.c)
    Minv = Mat2(M.d * r, -M.b * r, -M.c * r, M.a * r)
    JM = mul2(full2(J), Minv)  # J (I + P_pp J)^-1, symmetric in exact arithmetic
    Cp = full2(cov.pp)
    G_p = mul2(Cp, JM)  # rows of P H^T J (I + ...)^-1 for the position ...
    G_v = mul2(transpose2(cov.pv), JM)  # ... and the velocity entries
    new_pp = sym_part2(mul2(G_p, Cp))
    new_pv = mul2(G_p, cov.pv)
    new_vv = sym_part2(mul2(G_v, cov.pv))
    cov = sym4_sub(cov, new_pp, new_pv, new_vv)
    rx, ry = yx - mean[0], yy - mean[1]
    return cov, gain_step(mean, G_p, G_v, rx, ry)


def _visible_samples(trajs, occ, P: int) -> Array:
    """Visibility of every sampled target ``[N1, T, P * S]`` (computed per sample, tiled)."""
    yx = jnp.transpose(trajs[..., 0], (1, 2, 0))  # [N1, T, S]
    yy = jnp.transpose(trajs[..., 1], (1, 2, 0))
    return jnp.tile(_visible(occ, yx, yy), (1, 1, P))


def _weighted_obs_info(yx, yy, px, py, vis, cams, weight: float, soft=None) -> Sym2:
    """Weighted sum of the agents' sighting information ``w sum_i H^T R_i^-1 H`` ``[T, B]``.

    ``w = 1/n`` is the fleet average (consensus on a complete graph), ``w = 1`` central fusion.

    ``R^-1``'s entries are :func:`jaxmtt.sensors.camera.noise_inv_entries`' (``"difference"``
    form: ``ib + c^2 (ia - ib)``, ``cs (ia - ib)``, ``ia - c^2 (ia - ib)``, ``ia`` weighted).
    ``soft``: each sighting weighted by the soft FoV (:func:`soft_square`) instead.
    """
    n = px.shape[0]
    acc = None
    for i in range(n):
        dx, dy = yx - px[i], yy - py[i]
        alpha, r0 = cams.alpha[i], cams.r0[i]
        if soft is None:
            seen, w = vis & fov_entries(dx, dy, cams.fov[i]), weight
        else:
            seen, w = vis, weight * soft_square(dx, dy, 0.5 * cams.fov[i], soft.edge)
        e = noise_inv_entries(dx, dy, alpha, r0, seen=seen, weight=w, form="difference")
        acc = e if acc is None else tuple(a + b for a, b in zip(acc, e, strict=True))
    return Sym2(*acc)


def _q_per_agent(
    trajs: Float[Array, "S N1 T 4"],
    inputs: PlanInputs,
    acts,
    scenario: Scenario,
    scan_keys: Array | None = None,
    soft: Soft | None = None,
):
    """One belief per agent, mixed by ``W^L`` (any graph).

    With ``scan_keys`` (the ``tracker`` fidelity) each agent's predicted tracks are updated by
    its imagined scan through JPDA (:func:`jaxmtt.planning.imagined.imagined_update`) instead of
    the perfectly associated information update; the rest of the rollout is the same.
    """
    belief, params = inputs.belief, inputs.params
    pl, cs = scenario.planner, scenario.consensus
    dtype = belief.mean.dtype
    S, T = trajs.shape[0], trajs.shape[2]
    P, n = acts[0].shape[0], acts[0].shape[2]
    B = P * S
    tau = scenario.sim.period
    m, h = rollout_steps(scenario)
    _, Qn = step_model(scenario)
    qa, qb, qc = _entries(Qn, dtype)
    valid = belief.valid[None, :, None]  # [1, T, 1]
    # the initial belief does not depend on agent or batch: [1, T, 1] until the first step
    cov = _map(lambda a: a[None, :, None], sym4_from_dense(belief.cov))
    mean0 = tuple(belief.mean[None, :, k, None] for k in range(4))
    omega = inv_sym4(cov)
    q = matvec_sym4(omega, mean0)
    px, py, plan, ys = _setup(trajs, inputs, acts, scenario)
    vis = _visible_samples(trajs, params.occ, P) & valid[0][None]  # [K1, T, B]
    v_max = params.v_max[:, None]
    eye = jnp.eye(n, dtype=dtype)[:, :, None]

    tracker = scan_keys is not None
    if tracker:
        model, draws, visible_fn = _imagined_scans(
            scan_keys, trajs, n, P, dtype, scenario, params.occ
        )

    def observe(px, py, cov, omega, q, yx, yy, vk, ax, ay, draw=None):
        """Move, predict and observe: the agents' beliefs before consensus."""
        mean = matvec_sym4(cov, q)
        px, py = _move(px, py, ax, ay, v_max, h, soft)
        mean = ncv_predict_mean_entries(*mean, h)
        cov = ncv_predict_cov_entries(cov, h, qa, qb, qc)
        if tracker:
            # the imagined scans, associated by JPDA, then back to information form
            cams = params.cams
            scan = imagined_scan(yx, yy, vk, px, py, cams, draw, model)
            cov = _map(lambda a: jnp.broadcast_to(a, (n, T, B)), cov)
            mean = tuple(jnp.broadcast_to(a, (n, T, B)) for a in mean)
            upd = imagined_update(cov, mean, valid, px, py, cams, scan, model, visible_fn)
            omega = inv_sym4(upd.cov)
            return px, py, omega, matvec_sym4(omega, upd.mean)
        # predict (covariance form) and back to information form
        omega = inv_sym4(cov)
        q = matvec_sym4(omega, mean)
        # observe the sampled targets
        J = _obs_info(yx, yy, px, py, vk, params.cams, soft)
        zx, zy = yx[None], yy[None]
        omega = omega._replace(pp=Sym2(omega.pp.a + J.a, omega.pp.b + J.b, omega.pp.d + J.d))
        q = (q[0] + J.a * zx + J.b * zy, q[1] + J.b * zx + J.d * zy, q[2], q[3])
        return px, py, omega, q

    def mix_reward(px, py, omega, q):
        """Consensus ``A = W^L`` from the proximity graph, the new covariances and the reward."""
        if cs.iterations > 0:
            A = _consensus_power(px, py, cs.comm_range, cs.weights, cs.iterations, eye)

            def mix(e, A=A):
                # sum_j A_ij e_j as element-wise adds: a reduce over the middle axis of
                # [n, n, T, B] compiles to a slow loop on CPU
                out = A[:, 0, None, :] * e[0][None]
                for j in range(1, n):
                    out = out + A[:, j, None, :] * e[j][None]
                return out

            omega = _map(mix, omega)
            q = tuple(mix(e) for e in q)
        cov = inv_sym4(omega)
        if pl.reward == "info_trace":
            per = omega.pp.a + omega.pp.d + omega.vv.a + omega.vv.d
        else:
            per = -(cov.pp.a + cov.pp.d)
        return cov, omega, q, jnp.mean(jnp.sum(jnp.where(valid, per, 0.0), axis=1), axis=0)

    # the loop carries the beliefs BEFORE consensus, so that the mixing, which reads every
    # agent's entries n times, reads materialised arrays (the loop boundary) instead of
    # recomputing their producers; a step is: mix and reward the previous step, then act,
    # move, predict and observe
    def prepare(carry, first):
        px, py, omega, q, _, _ = carry
        # step 0 starts from the planning belief itself (nothing to mix, no reward yet)
        return jax.lax.cond(first, lambda: aux0, lambda: mix_reward(px, py, omega, q))

    def base_of(carry, aux):
        cov, omega, q, _ = aux
        mean = matvec_sym4(cov, q)
        tr_om = omega.pp.a + omega.pp.d + omega.vv.a + omega.vv.d
        smass = carry[5]
        cells = None if wcols is None else (wcols[0], wcols[1], smass * wcols[2])
        return _base_action(
            mean[0], mean[1], tr_om, carry[0], carry[1], valid, params, tau, pl, cells, soft
        )

    def advance(carry, aux, yx, yy, vk, ax, ay, draw=None):
        px, py, _, _, total, smass = carry
        cov, omega, q, r = aux
        px, py, omega, q = observe(px, py, cov, omega, q, yx, yy, vk, ax, ay, draw)
        total = total + r
        if wcols is not None:
            smass = _look_all(smass, wcols, win, px, py, params.cams.fov)
            if pl.search_reward != "none":
                total = total + search_reward(wcols[3], smass, pl.search_cutoff)
        return px, py, omega, q, total, smass

    cov, omega, q = _map(lambda a: jnp.broadcast_to(a, (n, T, B)), (cov, omega, q))
    aux0 = (cov, omega, q, jnp.zeros((B,), dtype))
    win, wcols = _window_arrays(inputs, scenario) or (None, None)
    smass = None if wcols is None else jnp.broadcast_to(wcols[3], (wcols[3].shape[0], B))
    carry = (px, py, omega, q, jnp.zeros((B,), dtype), smass)
    fns = (prepare, base_of, advance)
    carry = _horizon(carry, ys, vis, plan, m, fns, draws if tracker else None)
    px, py, omega, q, total, _ = carry
    cov, _, _, r = mix_reward(px, py, omega, q)
    pos_trace = axis_sum(cov.pp.a + cov.pp.d, 0) / n  # fleet mean [T, B]
    total = total + r - _terminal(ys[-1], vis[-1], pos_trace, px, py, params, pl, soft)
    return jnp.mean(total.reshape(P, S), axis=1)


def _visible(occ, yx: Array, yy: Array) -> Array:
    """Not inside any occluding rectangle, polygon or circle (element-wise over ``[T, B]``).

    Circles: the reference's one formula (:func:`jaxmtt.world.occlusion.in_circles`), the
    circle axis minor, reduced with ``any``; rows with ``r = 0`` (padding) never occlude.
    """
    out = jnp.ones(yx.shape, bool)
    rects = occ.rects.astype(yx.dtype)
    for i in range(rects.shape[0]):
        out = out & ~in_rect(rects[i, 0], rects[i, 1], rects[i, 2], rects[i, 3], yx, yy)
    polys = occ.polys.astype(yx.dtype)
    for i in range(polys.shape[0]):
        vx, vy = polys[i, :, 0], polys[i, :, 1]
        wx, wy = jnp.roll(vx, 1), jnp.roll(vy, 1)
        inside = jnp.zeros(yx.shape, bool)
        for e in range(polys.shape[1]):
            inside = inside ^ edge_crossing(vx[e], vy[e], wx[e], wy[e], yx, yy)
        out = out & ~inside
    if occ.circles.shape[0]:
        circles = jnp.asarray(occ.circles, yx.dtype)
        out = out & ~jnp.any(in_circles(circles, yx, yy), axis=-1)
    return out


def _consensus_power(px, py, comm_range: float, kind: str, iterations: int, eye) -> Array:
    """``W^L`` per batch member, ``[n, n, B]``: :mod:`jaxmtt.consensus.graph`'s rules.

    The edge test (:func:`within_range`), the weights (:func:`weights_from_degrees`) and the power
    (:func:`consensus_power`) are the graph module's, broadcast over the batch; the sums over
    agents are element-wise adds (:func:`jaxmtt.utils.linalg.axis_sum`).
    """
    dx = px[:, None, :] - px[None, :, :]
    dy = py[:, None, :] - py[None, :, :]
    adj = within_range(dx * dx + dy * dy, comm_range) & (eye == 0)
    deg = axis_sum(adj.astype(px.dtype), 1)  # [n, B]
    W = weights_from_degrees(adj, deg, eye > 0, kind, row_sum=lambda off: axis_sum(off, 1))
    return consensus_power(
        W, iterations, matmul=lambda W, A: axis_sum(W[:, :, None, :] * A[None, :, :, :], 1)
    )
