"""Linear (rectangular) assignment in pure JAX: Bertsekas' auction with epsilon-scaling.

Given a cost matrix ``C`` of shape ``[n, m]`` and validity masks for its rows and columns, find a
matching ``pi`` of maximal cardinality ``min(n_valid, m_valid)`` between valid rows and valid
columns that minimises ``sum_i C[i, pi(i)]``. This is the problem that
``scipy.optimize.linear_sum_assignment`` solves; here it is written with fixed shapes and
``lax.while_loop`` so that it runs under ``jax.jit`` and ``jax.vmap`` (track-to-track
association in consensus, OSPA/GOSPA metrics).

Method (Bertsekas 1988, 1992):

1. **Square padding.** The problem is embedded in a ``K x K`` problem, ``K = max(n, m)``. Costs are
   normalised to ``[0, 1]`` over the valid pairs, ``c' = (C - c_min) / (c_max - c_min)``, and every
   entry that involves an invalid (or padding) row or column gets the constant dummy cost
   ``D = 2``. A ``k``-pair valid matching can always be extended by one valid pair at cost at most
   ``c'_max = 1``, so ``f(k + 1) <= f(k) + 1`` for the optimal ``k``-pair cost ``f``, and the padded
   cost of a ``k``-pair matching, ``f(k) + D (K - k)`` up to a constant, exceeds that of the best
   ``(k + 1)``-pair matching by at least ``D - 1 = 1``. Hence every padded assignment within
   ``< 1`` of the padded optimum has maximal cardinality and restricts to a rectangular optimum.
   The padded problem is transposed when there are more valid rows than valid columns (the shape
   stays ``K x K``, so this can depend on the masks): the bidders are then always the smaller
   valid side and the invalid rows (or columns) are dummy persons with a constant benefit row.
2. **Forward auction (Jacobi version).** With benefits ``a_ij = -c'_ij`` and prices ``p_j``, every
   unassigned real person ``i`` bids for its best object ``j* = argmax_j (a_ij - p_j)`` the price
   ``p_j* + (w1 - w2) + eps``, where ``w1, w2`` are its best and second-best values; each object
   goes to its highest bidder, whose bid becomes the new price, and the previous owner becomes
   unassigned. The identical dummy persons bid as one class (the auction for similar persons):
   the ``s`` free dummies bid for the ``s`` cheapest objects the class does not hold at the
   ``(s + 1)``-th lowest such price plus ``eps``, and the class lifts the prices of the objects it
   keeps to that level. This settles in one round what single dummies would settle by a price
   war of many ``eps`` steps. The phase ends when everyone is assigned; the assignment then
   satisfies ``eps``-complementary slackness (eps-CS),
   ``a_ij - p_j >= max_k (a_ik - p_k) - eps`` for every pair, and is within ``K * eps`` of the
   optimal padded total (exactly optimal for integer costs when ``K * eps`` is below their
   spacing).
3. **Epsilon-scaling.** ``eps`` runs from ``1/4`` down by a factor ``5`` per phase to
   ``eps_final = max(1e-9 / K, 32 * finfo(dtype).eps)`` (normalised units), keeping the prices
   and the pairs that still satisfy eps-CS between phases. Thus the total is within
   ``K * eps_final * (c_max - c_min)`` of optimal: about ``1e-9 (c_max - c_min)`` in float64 and
   ``3.8e-6 K (c_max - c_min)`` in float32 (the float32 floor keeps bid increments well above the
   rounding of prices of order one). Integer costs with spread below ``1 / (K * eps_final)``
   (``~2.6e5 / K`` in float32) are solved exactly. In practice the result matches
   ``scipy.optimize.linear_sum_assignment``'s optimal total to rounding in both precisions.

References:
    D. P. Bertsekas, "The auction algorithm: a distributed relaxation method for the assignment
    problem", Annals of Operations Research 14, 1988.
    D. P. Bertsekas and D. A. Castanon, "A forward/reverse auction algorithm for asymmetric
    assignment problems", Computational Optimization and Applications 1, 1992.
    D. P. Bertsekas and D. A. Castanon, "The auction algorithm for the transportation problem"
    (auction for similar persons), Annals of Operations Research 20, 1989.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np
from jax import lax

if TYPE_CHECKING:
    from jaxtyping import Array, ArrayLike, Bool, Float, Int

#: Initial epsilon of the scaling schedule, in normalised cost units (costs span ``[0, 1]``).
_EPS_START = 0.25
#: Factor by which epsilon shrinks from one scaling phase to the next.
_EPS_FACTOR = 5.0
#: Cost given to every pair that involves an invalid or padding row/column (normalised units).
_DUMMY_COST = 2.0


def final_epsilon(k: int, dtype) -> float:
    """Final epsilon of the scaling schedule for a ``K x K`` padded problem (normalised units).

    ``eps_final = max(1e-9 / K, 32 * finfo(dtype).eps)``; the assignment total is within
    ``K * eps_final * (c_max - c_min)`` of the optimum.

    Args:
        k: Size ``K = max(n, m)`` of the padded square problem.
        dtype: Floating dtype in which the auction runs.

    Returns:
        The final epsilon as a Python float.
    """
    return max(1e-9 / k, 32.0 * float(jnp.finfo(dtype).eps))


def _epsilon_schedule(k: int, dtype, tolerance: float | None = None) -> np.ndarray:
    eps_final = (
        final_epsilon(k, dtype)
        if tolerance is None
        else max(tolerance / k, final_epsilon(k, dtype))
    )
    n_phases = max(1, math.ceil(math.log(_EPS_START / eps_final) / math.log(_EPS_FACTOR)) + 1)
    schedule = _EPS_START / _EPS_FACTOR ** np.arange(n_phases, dtype=np.float64)
    return np.maximum(schedule, eps_final)


def _person_to_object(owner: Int[Array, " K"]) -> Int[Array, " K"]:
    """Invert ``owner[j]`` (person owning object ``j`` or -1) to ``assigned[i]`` (object or -1)."""
    k = owner.shape[0]
    match = owner[None, :] == jnp.arange(k)[:, None]  # [person, object]
    return jnp.where(jnp.any(match, axis=1), jnp.argmax(match, axis=1), -1).astype(jnp.int32)


def _auction(
    benefit: Float[Array, "K K"],
    persons: Bool[Array, " K"],
    eps_schedule: np.ndarray,
    max_iterations: int,
) -> tuple[Int[Array, " K"], Int[Array, ""], Bool[Array, ""]]:
    """Forward auction with eps-scaling on a square problem with identical dummy persons.

    Maximises ``sum_i benefit[i, pi(i)]`` over permutations ``pi``. Rows outside ``persons`` are
    dummy persons, whose benefit is the same for every object (their row is constant). Identical
    persons bid as a class (Bertsekas' auction for similar persons): the ``s`` free dummies bid
    for the ``s`` cheapest objects the class does not hold, each at the ``(s + 1)``-th lowest such
    price plus ``eps``, and the class lifts the objects it keeps to that level. Every dummy then
    holds an object within ``eps`` of the cheapest (its eps-CS), and one round settles what
    one-at-a-time bidding settles by a price war of many ``eps`` steps.
    Real persons make the usual forward-auction bid ``p_j* + (w1 - w2) + eps`` for their best
    object ``j*``; every object goes to its highest bidder. A phase ends when everyone is
    assigned; the next phase keeps the prices and the pairs that still satisfy
    ``eps``-complementary slackness ``a_ij - p_j >= max_k (a_ik - p_k) - eps``.

    Args:
        benefit: Square benefit matrix, entries of order one; constant on non-person rows.
        persons: Which rows are real persons (the others are identical dummies).
        eps_schedule: Decreasing epsilons, one per scaling phase (static).
        max_iterations: Cap on bidding rounds in each scaling phase.

    Returns:
        ``(assigned, rounds, converged)``: the object of each row (``-1`` for a row the cap
        stopped before it was assigned), the total number of bidding rounds, and whether every
        phase ended with a complete assignment.
    """
    k = benefit.shape[0]
    dtype = benefit.dtype
    objects = jnp.arange(k)
    low = jnp.asarray(jnp.finfo(dtype).min, dtype)
    epsilons = jnp.asarray(eps_schedule, dtype)
    dummies = ~persons

    def bidding_round(state):
        prices, owner, rounds, eps = state
        free = _person_to_object(owner) < 0
        # Real persons: bid for the best object.
        values = benefit - prices[None, :]
        best = jnp.argmax(values, axis=1)
        w1 = jnp.max(values, axis=1)
        if k > 1:
            w2 = jnp.max(jnp.where(best[:, None] == objects[None, :], low, values), axis=1)
        else:
            w2 = w1
        real_bid = w1 - w2 + eps + prices[best]
        # Free dummies bid as a class for the s cheapest objects the class does not hold, at the
        # (s + 1)-th lowest such price plus eps, and the class lifts the objects it keeps to the
        # same level, so that every dummy's object is within eps of the cheapest object.
        holder = jnp.clip(owner, 0, k - 1)
        dummy_held = (owner >= 0) & dummies[holder]
        free_dummy = free & dummies
        n_free = jnp.sum(free_dummy)
        n_outside = k - jnp.sum(dummy_held)
        order = jnp.argsort(jnp.where(dummy_held, jnp.finfo(dtype).max, prices), stable=True)
        level = prices[order[jnp.clip(jnp.minimum(n_free, n_outside - 1), 0, k - 1)]] + eps
        rank = jnp.cumsum(free_dummy) - 1
        target = jnp.where(free_dummy, order[jnp.clip(rank, 0, k - 1)], best)
        bid = jnp.where(dummies, level, real_bid)
        bidding = free[:, None] & (target[:, None] == objects[None, :])  # [person, object]
        bids = jnp.where(bidding, bid[:, None], low)
        has_bid = jnp.any(bidding, axis=0)
        prices = jnp.where(has_bid, jnp.max(bids, axis=0), prices)
        owner = jnp.where(has_bid, jnp.argmax(bids, axis=0).astype(jnp.int32), owner)
        lift = (n_free > 0) & (owner >= 0) & dummies[jnp.clip(owner, 0, k - 1)]
        prices = jnp.where(lift, jnp.maximum(prices, level), prices)
        return prices, owner, rounds + 1, eps

    def phase(index, state):
        prices, owner, rounds, converged = state
        eps = epsilons[index]
        # Warm start: keep the pairs that satisfy eps-CS for the new eps; free the others.
        values = benefit - prices[None, :]
        best = jnp.max(values, axis=1)
        holder = jnp.clip(owner, 0, k - 1)
        kept = (owner >= 0) & (values[holder, objects] >= best[holder] - eps)
        owner = jnp.where(kept, owner, -1)

        def not_done(s):
            return (s[2] - rounds < max_iterations) & jnp.any(s[1] < 0)

        prices, owner, rounds, _ = lax.while_loop(
            not_done, bidding_round, (prices, owner, rounds, eps)
        )
        return prices, owner, rounds, converged & jnp.all(owner >= 0)

    init = (
        jnp.zeros((k,), dtype),
        jnp.full((k,), -1, dtype=jnp.int32),
        jnp.asarray(0, dtype=jnp.int32),
        jnp.asarray(True),
    )
    _, owner, rounds, converged = lax.fori_loop(0, len(eps_schedule), phase, init)
    return _person_to_object(owner), rounds, converged


def _prepare(
    cost: ArrayLike, row_valid: ArrayLike | None, col_valid: ArrayLike | None
) -> tuple[Array, Array, Array]:
    cost = jnp.asarray(cost)
    if cost.ndim != 2:
        raise ValueError(f"cost must be a 2-D [n, m] matrix, got shape {cost.shape}")
    if not jnp.issubdtype(cost.dtype, jnp.floating):
        cost = cost.astype(jnp.result_type(float))
    n, m = cost.shape
    row_valid = (
        jnp.ones((n,), dtype=bool) if row_valid is None else jnp.asarray(row_valid, dtype=bool)
    )
    col_valid = (
        jnp.ones((m,), dtype=bool) if col_valid is None else jnp.asarray(col_valid, dtype=bool)
    )
    if row_valid.shape != (n,) or col_valid.shape != (m,):
        raise ValueError(
            f"row_valid/col_valid must have shapes ({n},)/({m},), "
            f"got {row_valid.shape}/{col_valid.shape}"
        )
    return cost, row_valid, col_valid


def _greedy(
    cost: Float[Array, "n m"], row_valid: Bool[Array, " n"], col_valid: Bool[Array, " m"]
) -> tuple[Int[Array, " n"], Bool[Array, ""]]:
    """The row-wise (or column-wise) minima, and whether they form an optimal assignment.

    When the smaller valid side (rows if ``n_valid <= m_valid``) picks its cheapest valid partner
    and no partner is picked twice, the picks reach the lower bound ``sum of the side's minima``
    of every maximal-cardinality assignment: they are an exact optimum. This is the common case
    of track-to-track association (every track has one clear partner), and it costs a few
    vector operations instead of an auction.
    """
    n, m = cost.shape
    pair = row_valid[:, None] & col_valid[None, :]
    big = jnp.finfo(cost.dtype).max
    c = jnp.where(pair, cost, big)
    by_rows = jnp.sum(row_valid) <= jnp.sum(col_valid)
    r_pick = jnp.argmin(c, axis=1).astype(jnp.int32)  # [n] column of each row
    c_pick = jnp.argmin(c, axis=0).astype(jnp.int32)  # [m] row of each column
    r_used = row_valid[:, None] & (r_pick[:, None] == jnp.arange(m)[None, :])  # [n, m]
    c_used = col_valid[None, :] & (c_pick[None, :] == jnp.arange(n)[:, None])  # [n, m]
    used = jnp.where(by_rows, r_used, c_used)
    distinct = jnp.all(jnp.sum(used, axis=0) <= 1) & jnp.all(jnp.sum(used, axis=1) <= 1)
    row_to_col = jnp.where(jnp.any(used, axis=1), jnp.argmax(used, axis=1), -1)
    return row_to_col.astype(jnp.int32), distinct


def _embedded_solve(
    cost: Float[Array, "n m"],
    row_valid: Bool[Array, " n"],
    col_valid: Bool[Array, " m"],
    max_iterations: int,
    tolerance: float | None,
    embed: tuple[Int[Array, " n"], Int[Array, " m"], int, int],
) -> tuple[Int[Array, " n"], Int[Array, ""], Bool[Array, ""]]:
    """The auction of the problem ``cost`` is a part of (see :func:`linear_assignment`'s ``embed``).

    The rows and columns are placed at their indices of the larger problem, whose other rows
    and columns are invalid, so the auction sees exactly the larger problem (its padding, its
    epsilon schedule, its tie-breaking by position); the result is mapped back.
    """
    row_index, col_index, n_full, m_full = embed
    full = (
        jnp.zeros((n_full, m_full), cost.dtype).at[row_index[:, None], col_index[None, :]].set(cost)
    )
    rows = jnp.zeros((n_full,), bool).at[row_index].set(row_valid)
    cols = jnp.zeros((m_full,), bool).at[col_index].set(col_valid)
    out, rounds, converged = _solve(full, rows, cols, max_iterations, tolerance)
    to_part = (
        jnp.full((m_full,), -1, jnp.int32)
        .at[col_index]
        .set(jnp.arange(col_index.shape[0], dtype=jnp.int32))
    )
    col = out[row_index]
    return jnp.where(col >= 0, to_part[jnp.clip(col, 0, m_full - 1)], -1), rounds, converged


def _solve(
    cost: Float[Array, "n m"],
    row_valid: Bool[Array, " n"],
    col_valid: Bool[Array, " m"],
    max_iterations: int,
    tolerance: float | None = None,
    shortcut: bool = False,
    embed: tuple | None = None,
) -> tuple[Int[Array, " n"], Int[Array, ""], Bool[Array, ""]]:
    if shortcut:
        # The auction runs only when the greedy picks are not provably optimal. A while_loop of
        # at most one pass, not a cond: under vmap a cond computes both branches, while a batched
        # while_loop runs its body only if some batch member needs it.
        greedy, ok = _greedy(lax.stop_gradient(cost), row_valid, col_valid)

        def auction(state):
            # Inputs made to depend on the loop state, so that XLA cannot hoist the auction's
            # set-up out of the loop (loop-invariant code motion would run it every time).
            c = jnp.where(state[3], jnp.zeros_like(cost), cost)
            if embed is not None:
                out, rounds, converged = _embedded_solve(
                    c, row_valid, col_valid, max_iterations, tolerance, embed
                )
            else:
                out, rounds, converged = _solve(c, row_valid, col_valid, max_iterations, tolerance)
            return out, rounds, converged, jnp.asarray(True)

        init = (greedy, jnp.asarray(0, jnp.int32), jnp.asarray(True), ok)
        out, rounds, converged, _ = lax.while_loop(lambda s: ~s[3], auction, init)
        return out, rounds, converged
    n, m = cost.shape
    k = max(n, m)
    dtype = cost.dtype
    # The assignment is piecewise constant in the costs: no gradient flows through the auction
    # (which also keeps reverse-mode AD of callers away from the while_loops).
    cost = lax.stop_gradient(cost)
    cost_sq = jnp.zeros((k, k), dtype).at[:n, :m].set(cost)
    rows = jnp.zeros((k,), bool).at[:n].set(row_valid)
    cols = jnp.zeros((k,), bool).at[:m].set(col_valid)
    pair = rows[:, None] & cols[None, :]
    cost_sq = jnp.where(pair, cost_sq, 0.0)  # invalid entries may hold inf/nan: never used
    any_pair = jnp.any(pair)
    big = jnp.finfo(dtype).max
    c_min = jnp.where(any_pair, jnp.min(jnp.where(pair, cost_sq, big)), 0.0)
    c_max = jnp.where(any_pair, jnp.max(jnp.where(pair, cost_sq, -big)), 0.0)
    spread = c_max - c_min
    scale = jnp.where(spread > 0, spread, 1.0)
    benefit = jnp.where(pair, -(cost_sq - c_min) / scale, -_DUMMY_COST).astype(dtype)

    # The smaller valid side bids: transposing the padded square problem keeps its shape, so the
    # choice can depend on the masks. Then no bidder needs a dummy object at the optimum.
    swap = jnp.sum(rows) > jnp.sum(cols)
    benefit = jnp.where(swap, benefit.T, benefit)
    persons = jnp.where(swap, cols, rows)
    benefit = jnp.where(persons[:, None], benefit, -_DUMMY_COST)
    assigned, rounds, converged = _auction(
        benefit, persons, _epsilon_schedule(k, dtype, tolerance), max_iterations
    )
    # Back to rows: without swap ``assigned`` maps rows to columns; with swap it maps columns to
    # rows, and its inverse maps rows to columns.
    row_to_col = jnp.where(swap, _person_to_object(assigned), assigned)
    col = row_to_col[:n]
    col_safe = jnp.clip(col, 0, m - 1)
    keep = row_valid & (col >= 0) & (col < m) & col_valid[col_safe]
    return jnp.where(keep, col, -1).astype(jnp.int32), rounds, converged


def linear_assignment(
    cost: Float[Array, "n m"],
    row_valid: Bool[Array, " n"] | None = None,
    col_valid: Bool[Array, " m"] | None = None,
    *,
    max_iterations: int = 10_000,
    tolerance: float | None = None,
    embed: tuple[Int[Array, " n"], Int[Array, " m"], int, int] | None = None,
) -> Int[Array, " n"]:
    """Minimum-cost rectangular assignment between valid rows and valid columns.

    Solves ``min_pi sum_{i in dom(pi)} C[i, pi(i)]`` over injective partial maps ``pi`` from valid
    rows to valid columns of maximal cardinality ``min(n_valid, m_valid)`` (the problem of
    ``scipy.optimize.linear_sum_assignment`` restricted to the valid sub-matrix), by Bertsekas'
    auction algorithm with epsilon-scaling on the ``K x K`` padded problem, ``K = max(n, m)``
    (see the module docstring). The returned total is within ``K * eps_final * (c_max - c_min)``
    of the optimum (:func:`final_epsilon`): ``~1e-9`` of the cost spread in float64 and
    ``~4e-6 K`` of it in float32; integer costs of moderate spread are solved exactly.

    Pure and fixed-shape: usable under ``jax.jit`` and ``jax.vmap`` (the caller jits).

    Args:
        cost: Cost matrix ``C``. Entries of valid pairs must be finite; entries of invalid rows or
            columns are ignored (they may be ``inf`` or ``nan``). Integer costs are cast to the
            default floating dtype.
        row_valid: Which rows take part (default: all).
        col_valid: Which columns take part (default: all).
        max_iterations: Cap on the bidding rounds of each epsilon-scaling phase (static). The
            default is far above what problems of a few dozen rows need; if the cap stops the
            last phase early, the rows it left unassigned get ``-1`` (the matching stays valid).
        tolerance: Optional bound on the suboptimality of the total as a fraction of the cost
            spread (``eps_final = tolerance / K``, never below :func:`final_epsilon`). Coarser
            tolerances need far fewer bidding rounds; ``None`` (default) solves to
            :func:`final_epsilon`. Track-to-track association uses ``1e-3``.
        embed: Optional ``(row_index, col_index, n_full, m_full)``: ``cost`` is the part of an
            ``[n_full, m_full]`` problem at those (distinct) rows and columns, whose other rows
            and columns are invalid. The result is then that of the larger problem, bit for
            bit (the greedy shortcut works on ``cost`` alone, the auction on the larger
            problem, whose padding, epsilon schedule and tie-breaking depend on its size), at
            the cost of the smaller one whenever the shortcut applies.

    Returns:
        ``row_to_col`` of shape ``[n]``, int32: the column assigned to row ``i``, or ``-1`` for an
        invalid row or a valid row left unassigned (more valid rows than valid columns). No
        column appears twice.

    Raises:
        ValueError: If ``cost`` is not 2-D, the masks have the wrong shapes, or
            ``max_iterations < 1``.
    """
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    if tolerance is not None and not (0.0 < tolerance <= 1.0):
        raise ValueError(f"tolerance must be in (0, 1], got {tolerance!r}")
    cost, row_valid, col_valid = _prepare(cost, row_valid, col_valid)
    n, m = cost.shape
    if n == 0 or m == 0:
        return jnp.full((n,), -1, dtype=jnp.int32)
    row_to_col, _, _ = _solve(cost, row_valid, col_valid, max_iterations, tolerance, True, embed)
    return row_to_col


def linear_assignment_info(
    cost: Float[Array, "n m"],
    row_valid: Bool[Array, " n"] | None = None,
    col_valid: Bool[Array, " m"] | None = None,
    *,
    max_iterations: int = 10_000,
) -> tuple[Int[Array, " n"], Int[Array, ""], Bool[Array, ""]]:
    """:func:`linear_assignment` plus diagnostics.

    Args:
        cost: As in :func:`linear_assignment`.
        row_valid: As in :func:`linear_assignment`.
        col_valid: As in :func:`linear_assignment`.
        max_iterations: As in :func:`linear_assignment`.

    Returns:
        ``(row_to_col, rounds, converged)``: the assignment, the total number of bidding rounds
        over all epsilon phases, and whether no phase hit ``max_iterations``.
    """
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be >= 1, got {max_iterations}")
    cost, row_valid, col_valid = _prepare(cost, row_valid, col_valid)
    n, m = cost.shape
    if n == 0 or m == 0:
        return (
            jnp.full((n,), -1, dtype=jnp.int32),
            jnp.asarray(0, dtype=jnp.int32),
            jnp.asarray(True),
        )
    return _solve(cost, row_valid, col_valid, max_iterations)


def assignment_cost(cost: Float[Array, "n m"], row_to_col: Int[Array, " n"]) -> Float[Array, ""]:
    """Total cost ``sum_{i : pi(i) >= 0} C[i, pi(i)]`` of an assignment.

    Args:
        cost: Cost matrix ``C``.
        row_to_col: Column of each row or ``-1`` (as returned by :func:`linear_assignment`).

    Returns:
        The summed cost of the assigned pairs (unassigned rows contribute nothing).
    """
    cost = jnp.asarray(cost)
    if not jnp.issubdtype(cost.dtype, jnp.floating):
        cost = cost.astype(jnp.result_type(float))
    n, m = cost.shape
    if n == 0 or m == 0:
        return jnp.zeros((), cost.dtype)
    assigned = row_to_col >= 0
    col = jnp.clip(row_to_col, 0, m - 1)
    picked = jnp.take_along_axis(cost, col[:, None], axis=1)[:, 0]
    return jnp.sum(jnp.where(assigned, picked, 0.0))
