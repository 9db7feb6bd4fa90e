"""Track-to-track association and consensus of information (Kullback-Leibler averaging).

Implements the paper's consensus step (Li, Krakow & Gopalswamy 2021, eq. (consensus)) on fleet
track tables with a leading agent axis. Every track is carried in information form,
``Omega = P^{-1}``, ``q = Omega x``; one consensus iteration replaces agent ``i``'s pair by the
weighted average over the holders of that track in ``N(i) ∪ {i}``:

    Omega_i(l+1) = sum_{j in H_i} w_ij Omega_j(l) / sum_{j in H_i} w_ij,
    q_i(l+1)     = sum_{j in H_i} w_ij q_j(l)     / sum_{j in H_i} w_ij,

where ``H_i ⊆ N(i) ∪ {i}`` are the agents that hold a copy of the track (neighbour ``j``'s copy is
the track that :func:`associate_tracks` matches to ``i``'s). The averaged Gaussian is the weighted
Kullback-Leibler average of the copies. Rules (sharing, non-holders, adoption) are described in
:func:`consensus` and in ``docs/consensus.md``, as are the communication faults it takes (the
links that work in each iteration, at most ``K`` tracks per message: :func:`message_tracks`).
"""

from __future__ import annotations

import numbers
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
from jax import lax

from jaxmtt.config import ConsensusConfig, check_field
from jaxmtt.consensus.graph import cap_degree, consensus_weights
from jaxmtt.types import CONFIRMED, EMPTY, TENTATIVE, TrackTable
from jaxmtt.utils.assignment import linear_assignment
from jaxmtt.utils.linalg import mahalanobis_sq, psd_inv, psd_solve, symmetrize

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

#: Values accepted by the ``share`` argument of :func:`consensus`.
SHARE_MODES = ("confirmed", "all")


def _check_positive(name: str, value) -> None:
    if isinstance(value, numbers.Real) and not (0.0 < float(value) < float("inf")):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _pair_d2(
    mean_a: Float[Array, "Ta 4"],
    cov_a: Float[Array, "Ta 4 4"],
    ok_a: Bool[Array, " Ta"],
    mean_b: Float[Array, "Tb 4"],
    cov_b: Float[Array, "Tb 4 4"],
    ok_b: Bool[Array, " Tb"],
) -> Float[Array, "Ta Tb"]:
    """Squared Mahalanobis distances of position differences, ``S = P_a,pos + P_b,pos``.

    Invalid slots get an identity position covariance so that every entry stays finite.
    """
    eye = jnp.eye(2, dtype=cov_a.dtype)
    pa = jnp.where(ok_a[:, None, None], cov_a[:, :2, :2], eye)
    pb = jnp.where(ok_b[:, None, None], cov_b[:, :2, :2], eye)

    def one(xa, pa_, xb, pb_):
        return mahalanobis_sq(xa, xb, pa_ + pb_)

    per_b = jax.vmap(one, in_axes=(None, None, 0, 0))
    return jax.vmap(per_b, in_axes=(0, 0, None, None))(mean_a[:, :2], pa, mean_b[:, :2], pb)


def associate_tracks(
    mean_a: Float[Array, "Ta 4"],
    cov_a: Float[Array, "Ta 4 4"],
    ok_a: Bool[Array, " Ta"],
    mean_b: Float[Array, "Tb 4"],
    cov_b: Float[Array, "Tb 4 4"],
    ok_b: Bool[Array, " Tb"],
    *,
    gate: float,
    label_a: Int[Array, " Ta"] | None = None,
    label_b: Int[Array, " Tb"] | None = None,
    embed: tuple[Int[Array, " Ta"], Int[Array, " Tb"], int, int] | None = None,
) -> Int[Array, " Ta"]:
    """Track-to-track association of two agents' tables (gated, one-to-one).

    The test statistic of slots ``a`` and ``b`` is the squared Mahalanobis distance of the
    position difference, ``d2_ab = (x_a - x_b)^T (P_a + P_b)^{-1} (x_a - x_b)`` on the position
    block (chi-square with 2 degrees of freedom when both tracks estimate the same target with
    independent errors; cross-covariances are ignored). Positions only, because velocities of
    young tracks are poorly determined and would make the statistic unreliable.

    The pair ``(a, b)`` is *allowed* when both are valid and ``d2_ab <= gate``. Its cost is
    ``d2_ab``, or ``0`` when both carry the same non-negative label (a track shared earlier:
    labels act as a prior, but never override the gate). Disallowed pairs get the finite cost
    ``(min(Ta, Tb) + 1) * gate``, larger than any sum of allowed costs, so the minimum-cost
    maximal-cardinality matching of :func:`jaxmtt.utils.assignment.linear_assignment` maximises
    the number of allowed pairs first and their total cost second; disallowed pairs are then
    dropped.

    Args:
        mean_a: Means of table ``a``, shape ``[Ta, 4]``.
        cov_a: Covariances of table ``a``, shape ``[Ta, 4, 4]``.
        ok_a: Which slots of ``a`` take part, shape ``[Ta]``.
        mean_b: Means of table ``b``, shape ``[Tb, 4]``.
        cov_b: Covariances of table ``b``, shape ``[Tb, 4, 4]``.
        ok_b: Which slots of ``b`` take part, shape ``[Tb]``.
        gate: Chi-square threshold on ``d2`` (e.g. 9.21 for 99 % with 2 degrees of freedom),
            ``> 0``.
        label_a: Optional labels of ``a`` (``-1`` = none), shape ``[Ta]``.
        label_b: Optional labels of ``b``, shape ``[Tb]``.
        embed: Optional ``(slots_a, slots_b, Ta_full, Tb_full)``: the two tables are the slots
            ``slots_a`` and ``slots_b`` (distinct, increasing) of tables of ``Ta_full`` and
            ``Tb_full`` slots whose other slots take no part; the result is then, bit for bit,
            the association of the full tables restricted to these slots (the disallowed cost
            and the auction are those of the full tables; :func:`linear_assignment`'s
            ``embed``).

    Returns:
        For each slot of ``a`` the matched slot of ``b``, or ``-1``; shape ``[Ta]``, int32.

    Raises:
        ValueError: If ``gate`` is a number that is not finite and positive.
    """
    _check_positive("gate", gate)
    ok_a = jnp.asarray(ok_a, dtype=bool)
    ok_b = jnp.asarray(ok_b, dtype=bool)
    ta, tb = ok_a.shape[0], ok_b.shape[0]
    d2 = _pair_d2(mean_a, cov_a, ok_a, mean_b, cov_b, ok_b)
    gate_arr = jnp.asarray(gate, dtype=d2.dtype)
    allowed = ok_a[:, None] & ok_b[None, :] & (d2 <= gate_arr)  # NaN compares False
    cost = jnp.where(allowed, d2, 0.0)
    if label_a is not None and label_b is not None:
        label_a = jnp.asarray(label_a)
        label_b = jnp.asarray(label_b)
        same = (label_a[:, None] == label_b[None, :]) & (label_a[:, None] >= 0)
        cost = jnp.where(same, 0.0, cost)
    if embed is not None:
        ta_full, tb_full = embed[2], embed[3]
    else:
        ta_full, tb_full = ta, tb
    big = (min(ta_full, tb_full) + 1) * gate_arr
    cost = jnp.where(allowed, cost, big)
    # Slots without any allowed partner take no part: they could only absorb disallowed pairs,
    # whose number is fixed by the number of allowed ones, so the optimal allowed pairs are the
    # same, and the common case (every track has at most one clear partner) is then solved by
    # the assignment's greedy shortcut instead of an auction.
    rows = ok_a & jnp.any(allowed, axis=1)
    cols = ok_b & jnp.any(allowed, axis=0)
    row_to_col = linear_assignment(cost, rows, cols, tolerance=1e-3, embed=embed)
    row_to_col = row_to_col.astype(jnp.int32)
    col = jnp.clip(row_to_col, 0, tb - 1)
    kept = (row_to_col >= 0) & jnp.take_along_axis(allowed, col[:, None], axis=1)[:, 0]
    return jnp.where(kept, row_to_col, -1).astype(jnp.int32)


def _to_information(
    mean: Float[Array, "T 4"], cov: Float[Array, "T 4 4"], ok: Bool[Array, " T"]
) -> tuple[Float[Array, "T 4 4"], Float[Array, "T 4"]]:
    """``Omega = P^{-1}``, ``q = Omega x`` per slot (identity / zero on slots not ``ok``)."""
    eye = jnp.eye(mean.shape[-1], dtype=cov.dtype)
    cov = jnp.where(ok[:, None, None], cov, eye)
    omega = jax.vmap(psd_inv)(cov)
    q = jnp.einsum("tij,tj->ti", omega, jnp.where(ok[:, None], mean, 0.0))
    return omega, q


def message_tracks(
    cov: Float[Array, "T 4 4"], shared: Bool[Array, " T"], capacity: int
) -> Bool[Array, " T"]:
    """The shared tracks one agent's message has room for (the bandwidth rule).

    Most informative first, measured by the position covariance: the ``capacity`` shared
    tracks of smallest ``tr(P_pos) = P_xx + P_yy`` are sent (ties: lower slot first); with
    ``capacity = 0`` or at least as many slots as shared tracks, every shared track is sent.

    Args:
        cov: The agent's track covariances, shape ``[T, 4, 4]``.
        shared: Its tracks that may be shared, shape ``[T]``.
        capacity: At most this many tracks per message (static, ``>= 0``; 0 = unlimited).

    Returns:
        The tracks sent, shape ``[T]`` (a subset of ``shared``).
    """
    t_cap = shared.shape[0]
    if capacity == 0 or capacity >= t_cap:
        return shared
    score = cov[:, 0, 0] + cov[:, 1, 1]
    slot = jnp.arange(t_cap)
    before = (score[None, :] < score[:, None]) | (
        (score[None, :] == score[:, None]) & (slot[None, :] < slot[:, None])
    )
    rank = jnp.sum(before & shared[None, :], axis=1)
    return shared & (rank < capacity)


def _map_agents(fn, *args):
    """``jax.vmap(fn)(*args)`` over the leading agent axis."""
    return jax.vmap(fn)(*args)


def _agent_update(
    i: Int[Array, ""],
    own: TrackTable,
    own_shared: Bool[Array, " T"],
    own_omega: Float[Array, "T 4 4"],
    own_q: Float[Array, "T 4"],
    w_row: Float[Array, " n"],
    adj_row: Bool[Array, " n"],
    fleet: TrackTable,
    fleet_sent: Bool[Array, "n T"],
    fleet_omega: Float[Array, "n T 4 4"],
    fleet_q: Float[Array, "n T 4"],
    gate: float,
    tentative_blocks_adoption: bool,
    visit_idx: Int[Array, " D"] | None = None,
    slots: tuple[Int[Array, "n T"], int] | None = None,
) -> TrackTable:
    """One consensus iteration for agent ``i`` (vmapped over agents by :func:`consensus`).

    Neighbours are visited in index order by a ``lax.scan``; each neighbour's sent tracks
    (``fleet_sent``: its shared tracks, or those of them its message has room for) are associated
    against ``i``'s shared tracks *plus the tracks adopted so far*, so two neighbours holding the
    same unmatched track produce a single adopted copy. The scan runs over every agent (a
    non-neighbour contributes nothing), or over ``visit_idx`` only: ``D`` agents in increasing
    index order that include every neighbour (``consensus(max_neighbours=D)``). ``slots``:
    the tables are a selection of the slots of larger tables (``consensus(slots=...)``).
    """
    n, t_cap = fleet_sent.shape
    dtype = own.cov.dtype
    w_self = w_row[i]
    nbr = adj_row & (jnp.arange(n) != i)
    tentative = (own.status == TENTATIVE) & ~own_shared

    init = dict(
        ref_mean=own.mean,
        ref_cov=own.cov,
        ref_ok=own_shared,
        ref_label=own.label,
        acc_omega=jnp.where(own_shared[:, None, None], w_self * own_omega, 0.0),
        acc_q=jnp.where(own_shared[:, None], w_self * own_q, 0.0),
        acc_w=jnp.where(own_shared, w_self, 0.0).astype(dtype),
        n_contrib=own_shared.astype(jnp.int32),
        adopted=jnp.zeros((t_cap,), dtype=bool),
        adopted_status=own.status,
    )

    def visit(carry, xs):
        mean_j, cov_j, status_j, label_j, shared_j, omega_j, q_j, w_ij, is_nbr = xs[:9]
        send = shared_j & is_nbr
        embed = None if slots is None else (slots[0][i], xs[9], slots[1], slots[1])

        def associate():
            return associate_tracks(
                carry["ref_mean"],
                carry["ref_cov"],
                carry["ref_ok"],
                mean_j,
                cov_j,
                send,
                gate=gate,
                label_a=carry["ref_label"],
                label_b=label_j,
                embed=embed,
            )

        # Skips the auction when j sends nothing (not a neighbour, or j == i); under vmap the
        # cond becomes a select, so this only saves work unbatched or with jit disabled.
        match = lax.cond(jnp.any(send), associate, lambda: jnp.full((t_cap,), -1, jnp.int32))
        got = match >= 0
        m = jnp.clip(match, 0, t_cap - 1)
        acc_omega = carry["acc_omega"] + jnp.where(got[:, None, None], w_ij * omega_j[m], 0.0)
        acc_q = carry["acc_q"] + jnp.where(got[:, None], w_ij * q_j[m], 0.0)
        acc_w = carry["acc_w"] + jnp.where(got, w_ij, 0.0)
        n_contrib = carry["n_contrib"] + got.astype(jnp.int32)

        # Adoption: j's sent tracks matched to none of i's (augmented) tracks fill i's free
        # slots, k-th candidate into the k-th free slot.
        matched_b = jnp.any(match[:, None] == jnp.arange(t_cap)[None, :], axis=0)
        cand = send & ~matched_b
        if tentative_blocks_adoption:
            d2 = _pair_d2(own.mean, own.cov, tentative, mean_j, cov_j, send)
            near = tentative[:, None] & (d2 <= jnp.asarray(gate, dtype=d2.dtype))
            cand = cand & ~jnp.any(near, axis=0)
        free = (own.status == EMPTY) & ~carry["adopted"]
        rank_c = jnp.cumsum(cand) - 1
        rank_f = jnp.cumsum(free) - 1
        pair = free[:, None] & cand[None, :] & (rank_f[:, None] == rank_c[None, :])
        take = jnp.any(pair, axis=1)
        src = jnp.argmax(pair, axis=1)

        new = dict(
            ref_mean=jnp.where(take[:, None], mean_j[src], carry["ref_mean"]),
            ref_cov=jnp.where(take[:, None, None], cov_j[src], carry["ref_cov"]),
            ref_ok=carry["ref_ok"] | take,
            ref_label=jnp.where(take, label_j[src], carry["ref_label"]),
            acc_omega=jnp.where(take[:, None, None], w_ij * omega_j[src], acc_omega),
            acc_q=jnp.where(take[:, None], w_ij * q_j[src], acc_q),
            acc_w=jnp.where(take, w_ij, acc_w),
            n_contrib=jnp.where(take, 1, n_contrib),
            adopted=carry["adopted"] | take,
            adopted_status=jnp.where(take, status_j[src], carry["adopted_status"]),
        )
        return new, None

    xs = (
        fleet.mean,
        fleet.cov,
        fleet.status,
        fleet.label,
        fleet_sent,
        fleet_omega,
        fleet_q,
        w_row.astype(dtype),
        nbr,
    )
    if slots is not None:
        xs = (*xs, slots[0])
    if visit_idx is not None:
        xs = tuple(a[visit_idx] for a in xs)
    out, _ = lax.scan(visit, init, xs)

    fused = out["ref_ok"]
    pos = out["acc_w"] > 0
    wsum = jnp.where(pos, out["acc_w"], 1.0)
    eye = jnp.eye(own.mean.shape[-1], dtype=dtype)
    omega = jnp.where(pos[:, None, None], symmetrize(out["acc_omega"] / wsum[:, None, None]), eye)
    q = jnp.where(pos[:, None], out["acc_q"] / wsum[:, None], 0.0)
    cov_f = jax.vmap(psd_inv)(omega)
    mean_f = jax.vmap(psd_solve)(omega, q)

    # A single contributor (own track with no matched neighbour, or a track adopted from one
    # neighbour) is copied exactly instead of going through P -> Omega -> P round-off.
    averaged = fused & (out["n_contrib"] > 1)
    single = fused & ~averaged
    mean = jnp.where(
        averaged[:, None], mean_f, jnp.where(single[:, None], out["ref_mean"], own.mean)
    )
    cov = jnp.where(
        averaged[:, None, None], cov_f, jnp.where(single[:, None, None], out["ref_cov"], own.cov)
    )
    adopted = out["adopted"]
    return TrackTable(
        mean=mean,
        cov=cov,
        status=jnp.where(adopted, out["adopted_status"], own.status).astype(own.status.dtype),
        history=jnp.where(adopted[:, None], False, own.history),
        n_counted=jnp.where(adopted, 0, own.n_counted).astype(own.n_counted.dtype),
        label=jnp.where(adopted, out["ref_label"], own.label).astype(own.label.dtype),
    )


def consensus(
    tables: TrackTable,
    adj: Bool[Array, "n n"],
    *,
    iterations: int,
    weights: str = "paper",
    gate: float,
    share: str = "confirmed",
    tentative_blocks_adoption: bool = False,
    links: Bool[Array, "L n n"] | None = None,
    max_tracks_per_message: int = 0,
    max_neighbours: int = 0,
    slots: tuple[Int[Array, "n T"], int] | None = None,
) -> TrackTable:
    """``L`` iterations of consensus of information over the fleet's track tables.

    Each iteration is synchronous (Jacobi): every agent ``i`` updates from the iteration-``l``
    tables of ``N(i) ∪ {i}``, with weights ``W = consensus_weights(adj, weights)``. For each track
    of ``i`` that is shared, with holders ``H_i`` (``i`` and the neighbours whose copy
    :func:`associate_tracks` matches to it):

        Omega_i(l+1) = sum_{j in H_i} w_ij Omega_j(l) / sum_{j in H_i} w_ij   (same for q),

    then ``P = Omega^{-1}`` and ``x = Omega^{-1} q`` by Cholesky (``Omega`` symmetrised).

    Rules:
        * Sharing: with ``share="confirmed"`` only ``CONFIRMED`` tracks are sent and fused;
          tentative tracks stay local and are returned bit-for-bit unchanged. ``share="all"``
          shares every non-empty track.
        * Non-holders: weights are renormalised over the holders; an agent without a copy
          contributes nothing (rather than zero information, which would dilute the
          information of the agents that see the target). When every agent holds every track,
          this is exactly ``x(l+1) = W x(l)``.
        * Adoption: a shared track of a neighbour matched to none of ``i``'s tracks is adopted
          into ``i``'s first ``EMPTY`` slot (silently dropped if there is none). Its value is the
          renormalised weighted average over the neighbours that hold it, its label and status
          are those of the lowest-index neighbour holding it, and its history is fresh
          (``n_counted = 0``, history all ``False``). Neighbours are visited in index order and
          associated against ``i``'s table as augmented so far, so one track yields one copy.
          With ``tentative_blocks_adoption=True`` a neighbour's track within the gate of one of
          ``i``'s (unshared) tentative tracks is not adopted (avoids a duplicate of a target
          that ``i`` is itself initiating); the tentative track is still untouched.
        * Labels: a fused track keeps ``i``'s own label, status and history.
        * A track with a single holder (no matched neighbour, or adopted from one neighbour) is
          copied exactly; disconnected agents are returned unchanged.
        * Message loss (``links``): in iteration ``l`` only the links of
          ``adj & links[l] & links[l]^T`` carry messages, and the weights are
          ``consensus_weights`` of that graph (Metropolis: doubly stochastic on the links that
          worked; paper: row-stochastic). With every link up the result is bit for bit that of
          ``links=None``.
        * Bandwidth (``max_tracks_per_message = K > 0``): in every iteration each agent sends
          only the ``K`` shared tracks of smallest position-covariance trace
          (:func:`message_tracks`); its own unsent tracks are still fused with what it
          receives.
        * Degree cap (``max_neighbours = D > 0``): the graph is first capped to at most ``D``
          links per agent (:func:`jaxmtt.consensus.graph.cap_degree`, by index; a caller that
          knows the positions caps by distance first, as the closed loop does), and each agent
          visits only its ``D`` candidate neighbours instead of all ``n`` agents: the same
          result as the uncapped call on the capped graph (tested), at ``D / n`` of the cost.

    Args:
        tables: Fleet track tables stacked on a leading agent axis (``mean f[n, T, 4]``, ...).
        adj: Boolean symmetric adjacency, shape ``[n, n]`` (diagonal ignored).
        iterations: Number of consensus iterations ``L``, in [0, 1000] (static). This and
            ``weights``, ``max_tracks_per_message``, ``max_neighbours`` are checked with the
            declarations of ``consensus.<name>`` (:class:`jaxmtt.config.ConsensusConfig`).
        weights: ``"paper"`` (``1 / (1 + d(i))``) or ``"metropolis"``; see
            :func:`jaxmtt.consensus.graph.consensus_weights`.
        gate: Chi-square gate on the position Mahalanobis distance for track-to-track
            association, ``> 0``.
        share: ``"confirmed"`` or ``"all"``.
        tentative_blocks_adoption: See the adoption rule above (static).
        links: Optional ``[L, n, n]`` masks of the links that work in each iteration
            (:func:`jaxmtt.consensus.graph.link_losses`); ``None``: every link of ``adj``.
        max_tracks_per_message: At most this many tracks per message (static, in [0, 256];
            ``0`` = unlimited).
        max_neighbours: At most this many links per agent (static, in [0, 1024]; ``0`` = no
            cap).
        slots: Optional ``(index, T_full)``: the tables are the slots ``index[i]`` (``[n, T]``,
            increasing in each row) of agent ``i``'s table of ``T_full`` slots, and the other
            slots of those tables are ``EMPTY`` and may not be filled (the caller checks that
            one selected slot stays ``EMPTY``: then no adoption needed one of the others). The
            result is, bit for bit, the selected slots of the full tables' result: only the
            auction of track-to-track association (rarely run) depends on the full size, and
            it is run on the full tables (:func:`associate_tracks`' ``embed``).

    Returns:
        The fleet tables after ``L`` iterations, same shapes and dtypes.

    Raises:
        ValueError: On an invalid ``iterations``, ``weights``, ``gate``, ``share``,
            ``links`` shape or ``max_tracks_per_message``.
    """
    for name, value in (
        ("iterations", iterations),
        ("weights", weights),
        ("max_tracks_per_message", max_tracks_per_message),
        ("max_neighbours", max_neighbours),
    ):  # the configuration's declared checks (consensus.<name>)
        check_field(ConsensusConfig, name, value, owner="consensus")
    if share not in SHARE_MODES:
        raise ValueError(f"share must be one of {SHARE_MODES}, got {share!r}")
    _check_positive("gate", gate)
    k_msg, d_cap = max_tracks_per_message, max_neighbours

    adj = jnp.asarray(adj, dtype=bool)
    visit = None  # [n, D]: the agents each agent visits (None: all of them)
    if 0 < d_cap < adj.shape[0] - 1:
        adj = cap_degree(adj, d_cap)
        off = adj & ~jnp.eye(adj.shape[0], dtype=bool)
        # each row: its neighbours first, then the others; the first D, in index order
        visit = jnp.sort(jnp.argsort(~off, axis=-1, stable=True)[:, :d_cap], axis=-1)
    w = consensus_weights(adj, weights).astype(tables.cov.dtype)
    n = adj.shape[0]
    agents = jnp.arange(n)
    if links is not None:
        links = jnp.asarray(links, dtype=bool)
        if links.shape != (iterations, n, n):
            raise ValueError(
                f"links must have shape (iterations, n, n) = {(iterations, n, n)}, got "
                f"{links.shape}"
            )

    def shared_mask(status):
        if share == "confirmed":
            return status == CONFIRMED
        return status != EMPTY

    def one_iteration(it, fleet: TrackTable) -> TrackTable:
        shared = shared_mask(fleet.status)
        omega, q = jax.vmap(_to_information)(fleet.mean, fleet.cov, shared)
        sent = shared
        if k_msg:
            sent = jax.vmap(message_tracks, in_axes=(0, 0, None))(fleet.cov, shared, k_msg)
        adj_l, w_l = adj, w
        if links is not None:
            up = links[it]
            adj_l = adj & up & up.T
            w_l = consensus_weights(adj_l, weights).astype(tables.cov.dtype)

        def update(i, own, own_shared, own_omega, own_q, w_row, adj_row, *visit_row):
            return _agent_update(
                i,
                own,
                own_shared,
                own_omega,
                own_q,
                w_row,
                adj_row,
                fleet,
                sent,
                omega,
                q,
                gate,
                tentative_blocks_adoption,
                *visit_row,
                slots=slots,
            )

        rows = () if visit is None else (visit,)
        return _map_agents(update, agents, fleet, shared, omega, q, w_l, adj_l, *rows)

    if iterations == 0:
        return tables
    return lax.fori_loop(0, iterations, one_iteration, tables)
