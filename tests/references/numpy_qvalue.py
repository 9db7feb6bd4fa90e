"""Numpy reference of the ``information``-fidelity Q-value (``docs/planning.md``).

The one numpy Q-value of the project: the tests compare the JAX kernels with it
(``tests/test_qvalue.py``, ``tests/test_nbo.py``) and ``benchmarks/bench_q.py`` times it as the
numpy baseline. Written from the spec, not from ``jaxmtt``: it imports nothing of the library and
takes plain Python numbers and numpy arrays (``world_from_scenario`` reads the configuration
directly, not ``fleet_params``). Every 4 x 4 inverse is ``np.linalg.inv`` (the library uses
closed forms), ``R^-1`` is the rotated inverse diagonal (``noise_cov``), and it has its own camera
noise, field of view, occlusion, proximity graph, consensus weights, base policy, speed clipping,
MWTP terminal cost and NCV model.

Every function is vectorised the way a careful numpy user would write it: over leading batch
axes (the Q-value batches candidates x samples, agents and tracks; only the horizon steps, the
consensus iterations, the occluders and MWTP's greedy assignment are Python loops), and works
unbatched on one sensor, target or agent set, as the tests call it. Coverage: both rewards,
``reward_every`` (``m`` imagined steps per control period), first actions (MCR) and
multi-period plans with a ``planned`` mask (NBO), the base policy's sign and search, rollout
fusion ``consensus`` (both weight rules, any ``L``) and ``central``, ``rollout_alpha``,
occlusion by rectangles and polygons, and the ``mwtp`` terminal cost.
"""

from __future__ import annotations

import math

import numpy as np

# ---------------------------------------------------------------------------------------------
# models (leading axes broadcast; points may carry more than (x, y): only [..., 0] and [..., 1]
# are read)
# ---------------------------------------------------------------------------------------------


def ncv(tau: float, sigma_a: float) -> tuple[np.ndarray, np.ndarray]:
    """NCV ``F``, ``Q`` over ``tau`` in ``(x, y, vx, vy)`` order (q = sigma_a^2)."""
    q = sigma_a**2
    F = np.eye(4)
    F[0, 2] = F[1, 3] = tau
    Q = np.zeros((4, 4))
    for p, v in ((0, 2), (1, 3)):
        Q[p, p] = q * tau**3 / 3.0
        Q[p, v] = Q[v, p] = q * tau**2 / 2.0
        Q[v, v] = q * tau
    return F, Q


def noise_cov(sensor, target, alpha, r0, *, inverse: bool = False) -> np.ndarray:
    """The paper's ``R = alpha G(rho) diag(0.1 r, 0.1 pi r) G(rho)^T``, ``r = max(d, r0)``.

    Returns ``[..., 2, 2]``; ``alpha`` and ``r0`` broadcast against the batch axes. With
    ``inverse``: ``R^-1 = G diag(1 / (0.1 r), 1 / (0.1 pi r)) G^T / alpha`` (``G`` is a rotation).
    """
    sensor, target = np.asarray(sensor, float), np.asarray(target, float)
    dx, dy = target[..., 0] - sensor[..., 0], target[..., 1] - sensor[..., 1]
    r = np.maximum(np.hypot(dx, dy), r0)
    rho = np.arctan2(dy, dx)  # arctan2(0, 0) = 0
    c, s = np.cos(rho), np.sin(rho)
    G = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
    D = np.zeros(G.shape)
    D[..., 0, 0] = 0.1 * r
    D[..., 1, 1] = 0.1 * math.pi * r
    alpha = np.asarray(alpha, float)[..., None, None]
    if inverse:
        D[..., 0, 0], D[..., 1, 1] = 1.0 / D[..., 0, 0], 1.0 / D[..., 1, 1]
        return (G @ D @ np.swapaxes(G, -1, -2)) / alpha
    return alpha * (G @ D @ np.swapaxes(G, -1, -2))


def in_fov(sensor, target, fov):
    """Square FoV of side ``fov`` centred on the sensor, boundary included."""
    sensor, target = np.asarray(sensor, float), np.asarray(target, float)
    half = np.asarray(fov, float) / 2
    return (np.abs(target[..., 0] - sensor[..., 0]) <= half) & (
        np.abs(target[..., 1] - sensor[..., 1]) <= half
    )


def in_rect(rect, p):
    """``rect = (x_min, x_max, y_min, y_max)``, boundary included."""
    p = np.asarray(p, float)
    x, y = p[..., 0], p[..., 1]
    return (rect[0] <= x) & (x <= rect[1]) & (rect[2] <= y) & (y <= rect[3])


def in_polygon(poly, p):
    """Even-odd ray casting (horizontal ray towards +x)."""
    p = np.asarray(p, float)
    px, py = p[..., 0], p[..., 1]
    inside = np.zeros(px.shape, bool)
    m = len(poly)
    for a in range(m):
        (x1, y1), (x2, y2) = poly[a], poly[(a + 1) % m]
        if y1 == y2:  # a horizontal edge never crosses the ray
            continue
        crosses = (y1 > py) != (y2 > py)
        x_at = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (px < x_at)
    return inside


def occluded(rects, polygons, p):
    """Whether ``p`` lies in any rectangle or polygon."""
    p = np.asarray(p, float)
    out = np.zeros(p.shape[:-1], bool)
    for r in rects:
        out |= in_rect(r, p)
    for g in polygons:
        out |= in_polygon(g, p)
    return out


def weights(pos, comm_range: float, kind: str) -> np.ndarray:
    """Consensus weights ``[..., n, n]`` on the proximity graph ``||p_i - p_j|| <= d_c``."""
    pos = np.asarray(pos, float)
    n = pos.shape[-2]
    eye = np.eye(n, dtype=bool)
    d = pos[..., :, None, :] - pos[..., None, :, :]
    adj = (np.hypot(d[..., 0], d[..., 1]) <= comm_range) & ~eye
    deg = adj.sum(-1)
    if kind == "paper":
        return np.where(adj | eye, 1.0 / (1.0 + deg)[..., :, None], 0.0)
    if kind == "metropolis":
        W = np.where(adj, 1.0 / (1.0 + np.maximum(deg[..., :, None], deg[..., None, :])), 0.0)
        return np.where(eye, 1.0 - W.sum(-1, keepdims=True), W)
    raise ValueError(kind)


def consensus_matrix(pos, comm_range: float, kind: str, iterations: int) -> np.ndarray:
    """``W^L`` (identity for ``L = 0``)."""
    pos = np.asarray(pos, float)
    A = np.broadcast_to(np.eye(pos.shape[-2]), (*pos.shape[:-2], pos.shape[-2], pos.shape[-2]))
    if iterations:
        W = weights(pos, comm_range, kind)
        for _ in range(iterations):
            A = W @ A
    return A


def clip(u, v_max) -> np.ndarray:
    """Scale ``u`` down to norm ``v_max`` if faster."""
    u = np.asarray(u, float)
    s = np.hypot(u[..., 0], u[..., 1])
    fast = s > v_max
    return u * np.where(fast, v_max / np.where(fast, s, 1.0), 1.0)[..., None]


def base_velocity(
    p, track_pos, traces, valid, v0, d0, tau, sign="toward", search="uncertain"
) -> np.ndarray:
    """Closest-to-uncertain rule: argmin tr(Omega) among valid tracks within ``d0``.

    ``search = "uncertain"``: with none within ``d0``, argmin among all valid tracks. Shapes:
    ``p [..., 2]``, ``track_pos [..., T, 2]``, ``traces [..., T]``, ``valid`` broadcast to
    ``[..., T]``, ``v0`` and ``d0`` to ``[...]``; ties go to the lower track index.
    """
    p, track_pos = np.asarray(p, float), np.asarray(track_pos, float)
    diff = track_pos[..., :2] - p[..., None, :2]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    valid = np.broadcast_to(np.asarray(valid, bool), dist.shape)
    ok = valid & (dist <= np.asarray(d0, float)[..., None])
    if search == "uncertain":
        ok = np.where(ok.any(-1, keepdims=True), ok, valid)
    best = np.argmin(np.where(ok, traces, np.inf), axis=-1)
    dv = np.take_along_axis(diff, best[..., None, None], axis=-2)[..., 0, :]
    dd = np.hypot(dv[..., 0], dv[..., 1])
    move = ok.any(-1) & (dd > 0)
    dd = np.where(move, dd, 1.0)
    speed = -np.asarray(v0, float) if sign == "paper" else np.minimum(v0, dd / tau)
    return np.where(move[..., None], (speed / dd)[..., None] * dv, 0.0)


def base_velocity_map(p, track_pos, traces, valid, v0, d0, tau, sign, cx, cy, detectable):
    """``search = "map"``: a track within ``d0``, else the best map cell, else any track.

    The cell maximises ``detectable / (1 + d / (v0 tau))`` (ties: lower index); ``cx, cy [C]``
    and ``detectable [..., C]``; shapes of the tracks as in :func:`base_velocity`.
    """
    p, track_pos = np.asarray(p, float), np.asarray(track_pos, float)
    diff = track_pos[..., :2] - p[..., None, :2]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    valid = np.broadcast_to(np.asarray(valid, bool), dist.shape)
    near = valid & (dist <= np.asarray(d0, float)[..., None])
    has_near, has_any = near.any(-1), valid.any(-1)
    t_near = np.argmin(np.where(near, traces, np.inf), axis=-1)
    t_any = np.argmin(np.where(valid, traces, np.inf), axis=-1)
    cdx = np.asarray(cx, float) - p[..., 0:1]
    cdy = np.asarray(cy, float) - p[..., 1:2]
    score = detectable / (1.0 + np.hypot(cdx, cdy) / (np.asarray(v0, float)[..., None] * tau))
    c = np.argmax(score, axis=-1)
    has_cell = score.max(-1) > 0

    def take(a, i):
        return np.take_along_axis(a, i[..., None], axis=-1)[..., 0]

    dx = np.where(
        has_near,
        take(diff[..., 0], t_near),
        np.where(has_cell, take(cdx, c), take(diff[..., 0], t_any)),
    )
    dy = np.where(
        has_near,
        take(diff[..., 1], t_near),
        np.where(has_cell, take(cdy, c), take(diff[..., 1], t_any)),
    )
    dd = np.hypot(dx, dy)
    move = (has_near | has_cell | has_any) & (dd > 0)
    dd = np.where(move, dd, 1.0)
    speed = -np.asarray(v0, float) if sign == "paper" else np.minimum(v0, dd / tau)
    return np.where(move[..., None], (speed / dd)[..., None] * np.stack([dx, dy], -1), 0.0)


def cell_view_fraction(cx, cy, wx, wy, px, py, fov):
    """Fraction of the ``wx x wy`` cell at ``(cx, cy)`` inside the square FoV at ``(px, py)``."""
    h = 0.5 * fov
    ox = np.clip(np.minimum(cx + wx / 2, px + h) - np.maximum(cx - wx / 2, px - h), 0, None)
    oy = np.clip(np.minimum(cy + wy / 2, py + h) - np.maximum(cy - wy / 2, py - h), 0, None)
    return (ox / wx) * (oy / wy)


def mwtp(y_end, visible, pos_trace, agent_pos, fov, gamma: float):
    """The multiple weighted trace penalty (``docs/planning.md``).

    Candidates: visible sampled targets outside every FoV; in decreasing trace order (ties: lower
    index first) each goes to the agent with the smallest distance + distance already given.
    Shapes: ``y_end [..., T, 2]``, ``visible`` and ``pos_trace [..., T]``, ``agent_pos [..., n,
    2]``, ``fov [n]``; returns ``[...]``.
    """
    y = np.asarray(y_end, float)[..., :2]
    ap = np.asarray(agent_pos, float)
    pos_trace = np.asarray(pos_trace, float)
    seen = in_fov(ap[..., None, :, :], y[..., :, None, :], np.asarray(fov, float)).any(-1)
    cand = np.asarray(visible, bool) & ~seen
    order = np.argsort(-pos_trace, axis=-1, kind="stable")
    n = ap.shape[-2]
    given = np.zeros(ap.shape[:-1])
    total = np.zeros(ap.shape[:-2])
    for j in range(y.shape[-2]):
        t = order[..., j : j + 1]
        yt = np.take_along_axis(y, t[..., None], axis=-2)  # [..., 1, 2]
        d = np.hypot(*np.moveaxis(yt - ap, -1, 0))  # [..., n]
        k = np.argmin(d + given, axis=-1)[..., None]
        dk = np.take_along_axis(d, k, axis=-1)[..., 0]
        c = np.take_along_axis(cand, t, axis=-1)[..., 0]
        total = total + np.where(c, gamma * dk * np.take_along_axis(pos_trace, t, -1)[..., 0], 0)
        given = given + np.where(c[..., None] & (np.arange(n) == k), dk[..., None], 0.0)
    return total


# ---------------------------------------------------------------------------------------------
# the Q-value
# ---------------------------------------------------------------------------------------------


def world_from_scenario(scenario) -> dict:
    """Plain numbers of a scenario (read directly from the config, not from ``fleet_params``)."""
    sim, pl, cs = scenario.sim, scenario.planner, scenario.consensus
    m = sim.steps_per_epoch if pl.reward_every == "sensing_step" else 1
    return dict(
        tau=sim.dt * sim.steps_per_epoch,
        m=m,
        h=sim.dt * sim.steps_per_epoch / m,
        sigma_a=scenario.target_sigma_a,
        horizon=pl.horizon,
        reward=pl.reward,
        sign=pl.base_policy_sign,
        search=pl.search,
        terminal=pl.terminal,
        gamma=pl.mwtp_gamma,
        fusion=pl.rollout_fusion,
        comm_range=cs.comm_range,
        weights=cs.weights,
        iterations=cs.iterations,
        rects=[tuple(r) for r in scenario.map.rects],
        polygons=[[tuple(v) for v in g] for g in scenario.map.polygons],
        fov=[a.sensor.fov for a in scenario.agents],
        alpha=[1.0 if pl.rollout_alpha == "cancel" else a.sensor.alpha for a in scenario.agents],
        r0=[a.sensor.r0 for a in scenario.agents],
        v_max=[a.v_max for a in scenario.agents],
        v0=[a.v0 for a in scenario.agents],
        d0=[a.sensor.fov * math.sqrt(2) if a.d0 is None else a.d0 for a in scenario.agents],
    )


def rollouts(
    trajs, mean, cov, valid, agent_pos, plans, w: dict, planned=None, window=None
) -> np.ndarray:
    """Sum of the horizon's rewards ``[P, S]`` of every plan and every sample.

    Args:
        trajs: Sampled target trajectories ``[S, K + 1, T, >= 2]``, ``K = horizon * m``.
        mean: Belief means ``[T, 4]``.
        cov: Belief covariances ``[T, 4, 4]``.
        valid: Which belief slots are tracks ``[T]``.
        agent_pos: Agent positions ``[n, 2]``.
        plans: ``[P, Np, n, 2]``: agent ``i`` of plan ``p`` flies ``plans[p, q, i]`` in control
            period ``q < Np`` where ``planned[q, i]``, the base policy elsewhere.
        w: The world's numbers (:func:`world_from_scenario`).
        planned: ``[Np, n]`` (default: everywhere).
        window: The undetected-target map the rollout imagines (``docs/search.md``): a dict of
            ``cx, cy, open, mass`` ``[C]``, ``wx, wy``, ``p_d``, ``cutoff`` and ``reward``
            (add the search term); every imagined camera's look multiplies a cell by
            ``1 - p_d * open * view fraction``, the reward gains ``(c^2 / 2) sum (m0 - m)``;
            ``w["search"] == "map"`` flies the base policy toward the mass. None: no map.

    Returns:
        ``[P, S]`` rollout values.
    """
    trajs = np.asarray(trajs, float)
    plans = np.asarray(plans, float)
    valid = np.asarray(valid, bool)
    P, Np, n = plans.shape[:3]
    S, T = trajs.shape[0], trajs.shape[2]
    planned = np.ones((Np, n), bool) if planned is None else np.asarray(planned, bool)
    tau, m, h = w["tau"], w["m"], w["h"]
    F, Q = ncv(h, w["sigma_a"])
    fov, alpha, r0 = (np.asarray(w[k], float)[:, None] for k in ("fov", "alpha", "r0"))
    v_max, v0, d0 = (np.asarray(w[k], float) for k in ("v_max", "v0", "d0"))
    # batch b = p * S + s; beliefs [B, n, T, ...] in information form, per agent
    B = P * S
    om0 = np.linalg.inv(np.asarray(cov, float))
    q0 = np.einsum("tij,tj->ti", om0, np.asarray(mean, float))
    Om = np.broadcast_to(om0, (B, n, T, 4, 4)).copy()
    q = np.broadcast_to(q0, (B, n, T, 4)).copy()
    pos = np.broadcast_to(np.asarray(agent_pos, float), (B, n, 2)).copy()
    plan = np.repeat(plans, S, axis=0)  # [B, Np, n, 2]
    ys = np.tile(trajs[..., :2], (P, 1, 1, 1))  # [B, K + 1, T, 2]
    total = np.zeros(B)
    act = None
    if window is not None:
        wcx, wcy = np.asarray(window["cx"], float), np.asarray(window["cy"], float)
        wopen, m0 = np.asarray(window["open"], float), np.asarray(window["mass"], float)
        smass = np.broadcast_to(m0, (B, m0.shape[0])).copy()
    for k in range(w["horizon"] * m):
        C = np.linalg.inv(Om)
        x = np.einsum("bntij,bntj->bnti", C, q)
        # 1-2. act (at the start of each control period; every agent decides on the positions
        # before the move) and move for one imagined step h
        if k % m == 0:
            per = k // m
            mine = planned[per] if per < Np else np.zeros(n, bool)
            act = plan[:, per] if per < Np else np.zeros((B, n, 2))
            if not mine.all():
                tr = np.trace(Om, axis1=-2, axis2=-1)
                if w["search"] == "map":
                    det = (smass * wopen)[:, None, :]  # [B, 1, C]
                    base = base_velocity_map(
                        pos, x, tr, valid, v0, d0, tau, w["sign"], wcx, wcy, det
                    )
                else:
                    base = base_velocity(pos, x, tr, valid, v0, d0, tau, w["sign"], w["search"])
                act = np.where(mine[:, None], act, base)
            act = clip(act, v_max)
        pos = pos + h * act
        if window is not None:
            for i in range(n):
                f = cell_view_fraction(
                    wcx,
                    wcy,
                    window["wx"],
                    window["wy"],
                    pos[:, i, 0:1],
                    pos[:, i, 1:2],
                    w["fov"][i],
                )
                smass = smass * (1.0 - window["p_d"] * wopen * f)
            if window["reward"]:
                total += 0.5 * window["cutoff"] ** 2 * (m0 - smass).sum(-1)
        # 3. predict
        C = F @ C @ F.T + Q
        x = x @ F.T
        Om = np.linalg.inv(C)
        q = np.einsum("bntij,bntj->bnti", Om, x)
        # 4. observe the sampled positions (noise free)
        y = ys[:, k + 1]  # [B, T, 2]
        seen = (valid & ~occluded(w["rects"], w["polygons"], y))[:, None]  # [B, 1, T]
        seen = seen & in_fov(pos[:, :, None], y[:, None], fov)  # [B, n, T]
        Rinv = noise_cov(pos[:, :, None], y[:, None], alpha, r0, inverse=True)  # [B, n, T, 2, 2]
        Rinv = np.where(seen[..., None, None], Rinv, 0.0)
        g = np.einsum("bntij,btj->bnti", Rinv, y)
        if w["fusion"] == "central":
            # one shared belief gets every sighting's full information
            Om[..., :2, :2] += Rinv.sum(1, keepdims=True)
            q[..., :2] += g.sum(1, keepdims=True)
        else:
            Om[..., :2, :2] += Rinv
            q[..., :2] += g
            # 5. consensus
            A = consensus_matrix(pos, w["comm_range"], w["weights"], w["iterations"])
            Om = np.einsum("bij,bjtxy->bitxy", A, Om)
            q = np.einsum("bij,bjtx->bitx", A, q)
        # 6. reward: mean over agents of the sum over valid tracks
        if w["reward"] == "info_trace":
            r = np.trace(Om, axis1=-2, axis2=-1)
        else:
            C = np.linalg.inv(Om)
            r = -(C[..., 0, 0] + C[..., 1, 1])
        total += np.where(valid, r, 0.0).sum(-1).mean(-1)
    if w["terminal"] == "mwtp":
        y_end = ys[:, -1]
        vis = valid & ~occluded(w["rects"], w["polygons"], y_end)
        C = np.linalg.inv(Om)
        ptr = (C[..., 0, 0] + C[..., 1, 1]).mean(1)  # [B, T]
        total -= mwtp(y_end, vis, ptr, pos, w["fov"], w["gamma"])
    return total.reshape(P, S)


def plan_values(
    trajs, mean, cov, valid, agent_pos, plans, scenario, planned=None, window=None
) -> np.ndarray:
    """``V[p] = (1/S) sum_s rollout(plan p, sample s)`` for plans ``[P, Np, n, 2]``."""
    w = world_from_scenario(scenario)
    return rollouts(trajs, mean, cov, valid, agent_pos, plans, w, planned, window).mean(1)


def q_values(trajs, mean, cov, valid, agent_pos, candidates, scenario, window=None) -> np.ndarray:
    """``Q[p] = (1/S) sum_s rollout(candidate p, sample s)`` for first actions ``[P, n, 2]``."""
    cands = np.asarray(candidates, float)[:, None]
    return plan_values(trajs, mean, cov, valid, agent_pos, cands, scenario, window=window)


def nominal(mean, horizon_steps: int, h: float, sigma_a: float) -> list:
    """The nominal trajectory ``[K + 1][T][4]``: every mean propagated by ``F`` without noise."""
    F, _ = ncv(h, sigma_a)
    x = [np.asarray(m, float) for m in mean]
    out = [x]
    for _ in range(horizon_steps):
        x = [F @ v for v in x]
        out.append(x)
    return out
