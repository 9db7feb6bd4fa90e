"""Tests for the auction linear-assignment solver against scipy's linear_sum_assignment.

Under ``jax.disable_jit()`` (the default for tests here) the auction's ``lax.while_loop``s run in
Python, op by op, and every new padded size ``K`` recompiles each eager op, so the unjitted tests
use a handful of problems, all with ``K = max(n, m) = 4``. The large sweeps over hundreds of seeded
matrices run the compiled, vmapped solver (marked ``jitted``); every sweep still compares with
scipy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from jaxmtt.utils.assignment import (
    assignment_cost,
    final_epsilon,
    linear_assignment,
    linear_assignment_info,
)

CAP = 8  # padded capacity of the masked sweeps: sizes 1..8 share one compiled shape


def _random_costs(rng: np.random.Generator, batch: int, n: int, m: int) -> np.ndarray:
    """Mix of continuous, tied (small integers) and large-magnitude cost matrices."""
    kind = rng.integers(0, 5, batch)[:, None, None]
    costs = rng.random((batch, n, m))
    costs = np.where(kind == 1, rng.integers(0, 5, (batch, n, m)), costs)
    costs = np.where(kind == 2, rng.integers(0, 2, (batch, n, m)), costs)
    costs = np.where(kind == 3, 1e3 * rng.normal(size=(batch, n, m)), costs)
    costs = np.where(kind == 4, 50.0 + rng.exponential(size=(batch, n, m)), costs)
    return costs.astype(np.float64)


def _random_masks(rng: np.random.Generator, batch: int, n: int, m: int):
    """Valid sets of random sizes 1..n (rows) and 1..m (columns) at random positions."""
    rows = np.zeros((batch, n), bool)
    cols = np.zeros((batch, m), bool)
    for b in range(batch):
        rows[b, rng.permutation(n)[: rng.integers(1, n + 1)]] = True
        cols[b, rng.permutation(m)[: rng.integers(1, m + 1)]] = True
    return rows, cols


def _scipy_optimum(cost: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> tuple[float, int]:
    sub = cost[np.ix_(np.flatnonzero(rows), np.flatnonzero(cols))]
    if sub.size == 0:
        return 0.0, 0
    r, c = linear_sum_assignment(sub)
    return float(sub[r, c].sum()), len(r)


def _check_solution(cost, rows, cols, row_to_col, rtol):
    """Valid matching of maximal cardinality whose total equals scipy's optimum."""
    row_to_col = np.asarray(row_to_col)
    n, m = cost.shape
    assert row_to_col.shape == (n,)
    assert np.all(row_to_col[~rows] == -1), "invalid rows must be unassigned"
    assigned = row_to_col >= 0
    used = row_to_col[assigned]
    assert np.all(used < m)
    assert len(np.unique(used)) == len(used), "a column is used twice"
    assert np.all(cols[used]), "an invalid column is used"
    best, cardinality = _scipy_optimum(cost, rows, cols)
    assert assigned.sum() == cardinality, "matching is not of maximal cardinality"
    total = float(cost[np.flatnonzero(assigned), used].sum())
    scale = max(abs(best), np.abs(cost[np.ix_(rows, cols)]).max(initial=0.0), 1e-12)
    assert abs(total - best) <= rtol * scale, (total, best)


# ---------------------------------------------------------------------------- unjitted, few cases


@pytest.mark.parametrize(
    ("n", "m", "masked", "seed"),
    [(4, 4, False, 0), (1, 4, False, 1), (2, 4, False, 2), (4, 3, False, 3), (4, 4, True, 4)],
)
def test_matches_scipy_unjitted(n, m, masked, seed):
    rng = np.random.default_rng(seed)
    cost = _random_costs(rng, 1, n, m)[0]
    if masked:
        rows, cols = _random_masks(rng, 1, n, m)
        rows, cols = rows[0], cols[0]
    else:
        rows, cols = np.ones(n, bool), np.ones(m, bool)
    out = linear_assignment(jnp.asarray(cost, jnp.float32), rows, cols)
    _check_solution(cost, rows, cols, out, rtol=1e-4)


def test_integer_ties_exact():
    cost = np.array([[1, 1, 2, 1], [1, 1, 2, 1], [0, 0, 0, 0], [3, 1, 1, 3]])
    out = linear_assignment(cost)  # integer input is cast to the default float dtype
    _check_solution(cost.astype(float), np.ones(4, bool), np.ones(4, bool), out, rtol=0.0)


def test_all_rows_invalid_returns_minus_one():
    cost = jnp.arange(12.0).reshape(3, 4)
    out = linear_assignment(cost, jnp.zeros(3, bool), jnp.ones(4, bool))
    np.testing.assert_array_equal(out, -np.ones(3, int))
    out = linear_assignment(cost, jnp.ones(3, bool), jnp.zeros(4, bool))
    np.testing.assert_array_equal(out, -np.ones(3, int))
    assert float(assignment_cost(cost, out)) == 0.0


def test_empty_shapes():
    assert linear_assignment(jnp.zeros((0, 3))).shape == (0,)
    np.testing.assert_array_equal(linear_assignment(jnp.zeros((3, 0))), -np.ones(3, int))


def test_invalid_entries_are_ignored():
    cost = np.array(
        [[1.0, np.inf, 3.0, 0.0], [np.nan, np.nan, np.nan, 0.0], [2.0, -np.inf, 1.0, 0.0]]
    )
    rows = np.array([True, False, True])
    cols = np.array([True, False, True, False])
    out = linear_assignment(cost, rows, cols)
    np.testing.assert_array_equal(out, [0, -1, 2])


def test_more_rows_than_columns_leaves_rows_unassigned():
    cost = np.array([[5.0], [1.0], [3.0], [7.0]])
    np.testing.assert_array_equal(linear_assignment(cost), [-1, 0, -1, -1])
    cost = np.array([[4.0, 1.0], [2.0, 8.0], [0.0, 9.0], [6.0, 6.0]])
    np.testing.assert_array_equal(linear_assignment(cost), [1, -1, 0, -1])


def test_assignment_cost():
    cost = jnp.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    assert float(assignment_cost(cost, jnp.array([1, -1, 0]))) == 7.0


def test_constant_costs():
    const = np.full((3, 4), 2.5)
    _check_solution(const, np.ones(3, bool), np.ones(4, bool), linear_assignment(const), 0.0)


def test_iteration_cap_keeps_a_valid_matching():
    rng = np.random.default_rng(3)
    cost = jnp.asarray(rng.random((4, 4)), jnp.float32)
    out, _, converged = linear_assignment_info(cost, max_iterations=1)
    out = np.asarray(out)
    used = out[out >= 0]
    assert len(np.unique(used)) == len(used)
    assert not bool(converged)


def test_validation():
    with pytest.raises(ValueError, match="max_iterations"):
        linear_assignment(jnp.zeros((2, 2)), max_iterations=0)
    with pytest.raises(ValueError, match="2-D"):
        linear_assignment(jnp.zeros(3))
    with pytest.raises(ValueError, match="row_valid"):
        linear_assignment(jnp.zeros((2, 3)), jnp.ones(3, bool))


def test_final_epsilon_floor():
    assert final_epsilon(8, jnp.float64) == pytest.approx(1e-9 / 8)
    assert final_epsilon(8, jnp.float32) == pytest.approx(32 * float(np.finfo(np.float32).eps))


# ------------------------------------------------------------------------ compiled, large sweeps


@pytest.mark.jitted
@pytest.mark.parametrize(("use_x64", "rtol"), [(False, 1e-4), (True, 1e-6)])
def test_matches_scipy_masked_sweep(use_x64, rtol):
    """400 seeded problems, valid sizes 1..8 x 1..8 (square and rectangular) inside an 8 x 8."""
    rng = np.random.default_rng(2024)
    batch = 400
    costs = _random_costs(rng, batch, CAP, CAP)
    rows, cols = _random_masks(rng, batch, CAP, CAP)
    rows[:40] = True  # a block of fully valid square problems
    cols[:40] = True
    with jax.enable_x64(use_x64):
        dtype = jnp.float64 if use_x64 else jnp.float32
        solve = jax.jit(jax.vmap(linear_assignment_info))
        out, rounds, converged = solve(jnp.asarray(costs, dtype), rows, cols)
    assert bool(jnp.all(converged))
    for b in range(batch):
        _check_solution(costs[b], rows[b], cols[b], out[b], rtol)
    assert int(jnp.max(rounds)) < 10_000


@pytest.mark.jitted
@pytest.mark.parametrize(("n", "m"), [(1, 6), (3, 7), (7, 2)])
def test_matches_scipy_rectangular_shapes(n, m):
    """Genuinely rectangular arrays (padding path), with and without masks, float32."""
    rng = np.random.default_rng(100 * n + m)
    batch = 60
    costs = _random_costs(rng, batch, n, m)
    rows, cols = _random_masks(rng, batch, n, m)
    rows[: batch // 2] = True
    cols[: batch // 2] = True
    solve = jax.jit(jax.vmap(linear_assignment))
    out = solve(jnp.asarray(costs, jnp.float32), rows, cols)
    for b in range(batch):
        _check_solution(costs[b], rows[b], cols[b], out[b], rtol=1e-4)


@pytest.mark.jitted
def test_jitted_vmap_matches_unjitted():
    rng = np.random.default_rng(11)
    batch, n, m = 3, 4, 3
    costs = jnp.asarray(rng.random((batch, n, m)), jnp.float32)  # no ties: a unique optimum
    rows, cols = _random_masks(rng, batch, n, m)
    jitted = jax.jit(jax.vmap(linear_assignment))(costs, rows, cols)
    with jax.disable_jit():
        # vmap of the eager while_loops is very slow: compare item by item.
        eager = np.stack([linear_assignment(costs[b], rows[b], cols[b]) for b in range(batch)])
    np.testing.assert_array_equal(np.asarray(jitted), eager)


@pytest.mark.jitted
def test_large_offset_costs(x64):
    """A large common offset (float64): the auction normalises by the spread of the valid costs."""
    rng = np.random.default_rng(7)
    costs = 1e6 + rng.random((20, 5, 5))
    out = jax.jit(jax.vmap(linear_assignment))(costs)
    ones = np.ones(5, bool)
    for b in range(len(costs)):
        _check_solution(costs[b], ones, ones, out[b], rtol=1e-12)


@pytest.mark.jitted
def test_greedy_shortcut_matches_scipy_and_is_exercised():
    """Near-diagonal problems (the track-association case) mixed with random ones, vmapped.

    The greedy picks are taken only when they are provably optimal (distinct minima of the
    smaller side); the rest goes to the auction. Both kinds occur in the batch, and every
    answer is scipy's optimum.
    """
    from jaxmtt.utils.assignment import _greedy

    rng = np.random.default_rng(5)
    batch = 200
    costs = _random_costs(rng, batch, CAP, CAP)
    rows, cols = _random_masks(rng, batch, CAP, CAP)
    perm = np.stack([rng.permutation(CAP) for _ in range(batch)])
    clear = np.arange(batch) % 2 == 0  # half: one clear partner per row
    costs[clear] = 10.0 + costs[clear]
    for b in np.flatnonzero(clear):
        costs[b, np.arange(CAP), perm[b]] = rng.random(CAP)
    _, ok = jax.jit(jax.vmap(_greedy))(jnp.asarray(costs, jnp.float32), rows, cols)
    ok = np.asarray(ok)
    assert ok[clear].sum() > ok[~clear].sum() and ok.sum() >= 40 and (~ok).sum() >= 40  # both paths
    out = jax.jit(jax.vmap(linear_assignment))(jnp.asarray(costs, jnp.float32), rows, cols)
    for b in range(batch):
        _check_solution(costs[b], rows[b], cols[b], out[b], rtol=1e-4)


#: the compiled solvers of the full problem and of its embedded part, shared by the seeds (same
#: shapes; the part's indices are arguments)
_SOLVE_FULL = jax.jit(lambda c, r, q: linear_assignment(c, r, q, tolerance=1e-3))
_SOLVE_PART = jax.jit(
    lambda c, r, q, ri, ci: linear_assignment(c, r, q, tolerance=1e-3, embed=(ri, ci, 24, 24))
)


@pytest.mark.jitted
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_embedded_problem_equals_the_larger_problem(seed):
    """``embed``: a part of a larger problem (whose other rows and columns are invalid) gives
    the larger problem's assignment, also when its greedy picks conflict (the auction runs).
    Compiled, as the tracker runs it (eagerly, the 24 x 24 auction's ops compile one by one)."""
    rng = np.random.default_rng(seed)
    n_full, k = 24, 8
    rows_ix = np.sort(rng.choice(n_full, k, replace=False)).astype(np.int32)
    cols_ix = np.sort(rng.choice(n_full, k, replace=False)).astype(np.int32)
    part = rng.uniform(0.0, 1.0, (k, k)).astype(np.float32)
    part[:, 0] = 0.01  # every row's cheapest column is column 0: the auction must run
    rv = rng.uniform(size=k) < 0.9
    cv = rng.uniform(size=k) < 0.9
    full = np.full((n_full, n_full), np.nan, np.float32)
    full[np.ix_(rows_ix, cols_ix)] = part
    frv = np.zeros(n_full, bool)
    fcv = np.zeros(n_full, bool)
    frv[rows_ix], fcv[cols_ix] = rv, cv
    assert n_full == 24  # the solvers' static size
    ref = _SOLVE_FULL(full, frv, fcv)
    emb = _SOLVE_PART(part, rv, cv, jnp.asarray(rows_ix), jnp.asarray(cols_ix))
    to_part = {int(c): j for j, c in enumerate(cols_ix)}
    expect = [to_part[int(c)] if c >= 0 else -1 for c in np.asarray(ref)[rows_ix]]
    np.testing.assert_array_equal(np.asarray(emb), expect)
