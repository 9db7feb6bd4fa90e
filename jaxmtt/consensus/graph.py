"""Communication graph of the fleet and consensus weight matrices.

The fleet is an undirected proximity graph ``G = (V, E)``: agents ``i != j`` are neighbours when
``||p_i - p_j|| <= d_c`` (the paper's universal communication range). ``N(i)`` is the neighbour
set and ``d(i) = |N(i)|`` the degree. Consensus weights ``W`` (``f[n, n]``) are supported on
``N(i) ∪ {i}``.

Communication faults (``docs/consensus.md``, "Communication faults"): :func:`link_losses` draws
which links work in each consensus iteration (independent losses, a lost link is lost both
ways), :func:`dropout_active` which agents are in the network at a sensing instant; the
consensus then weighs each iteration on the graph of the links that worked.

The entry-level closed forms are written here once, broadcastable over trailing batch axes, and
called both by the matrix code below and by the planner's fused Q kernel
(``jaxmtt.planning.fused``, on ``[n, n, batch]`` arrays): :func:`within_range` (an edge),
:func:`weights_from_degrees` (``W`` from the adjacency and the degrees) and
:func:`consensus_power` (``W^L``).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxmtt.config import ConsensusConfig, check_field
from jaxmtt.config.choices import CONSENSUS_WEIGHTS

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float, Int

#: Weight kinds accepted by :func:`consensus_weights` (``consensus.weights``, defined once in
#: :mod:`jaxmtt.config.choices`).
WEIGHT_KINDS = CONSENSUS_WEIGHTS

#: ``fold_in`` tag of the message-loss key: ``fold_in(scan_key, COMMS_TAG)`` (a new stream,
#: so the scan's other draws are unchanged; drawn only when ``consensus.p_loss`` is set).
COMMS_TAG = 0x636F6D6D  # "comm"


def proximity_graph(
    positions: Float[Array, "n 2"],
    comm_range: float,
    active: Bool[Array, " n"] | None = None,
) -> Bool[Array, "n n"]:
    """Adjacency matrix of the proximity (disc) communication graph.

    ``A_ij = [i != j] * [active_i and active_j] * [||p_i - p_j||^2 <= d_c^2]``. The comparison is
    made on squared distances, so the matrix is exactly symmetric and needs no square root.

    Args:
        positions: Agent positions ``p_i``, shape ``[n, 2]``.
        comm_range: Communication range ``d_c`` in [0, 1e9] (a Python number is checked as
            ``consensus.comm_range``; an array is accepted as is so that the range may be
            traced).
        active: Optional mask of agents that take part; inactive agents have no edges.

    Returns:
        Boolean adjacency ``A``, shape ``[n, n]``, symmetric with a ``False`` diagonal.

    Raises:
        ConfigError: If ``comm_range`` is a number outside [0, 1e9] (a ``ValueError``).
    """
    if isinstance(comm_range, numbers.Real):  # consensus.comm_range's declared check
        check_field(ConsensusConfig, "comm_range", comm_range, owner="consensus")
    positions = jnp.asarray(positions)
    n = positions.shape[0]
    diff = positions[:, None, :] - positions[None, :, :]
    dist_sq = jnp.sum(diff * diff, axis=-1)
    d_c = jnp.asarray(comm_range, dtype=positions.dtype)
    adj = within_range(dist_sq, d_c) & ~jnp.eye(n, dtype=bool)
    if active is not None:
        active = jnp.asarray(active, dtype=bool)
        adj = adj & active[:, None] & active[None, :]
    return adj


def within_range(
    dist_sq: Float[Array, "..."], comm_range: float | Float[Array, "..."]
) -> Bool[Array, "..."]:
    """The edge test of :func:`proximity_graph` on squared distances: ``|p_i - p_j|^2 <= d_c^2``.

    Broadcasting; the fused Q kernel calls it on its ``[n, n, batch]`` squared distances.
    """
    return dist_sq <= comm_range * comm_range


def cap_degree(
    adj: Bool[Array, "n n"],
    max_degree: int,
    positions: Float[Array, "n 2"] | None = None,
) -> Bool[Array, "n n"]:
    """At most ``max_degree`` links per agent: the mutual choices of the nearest neighbours.

    Each agent keeps its ``max_degree`` nearest neighbours of ``adj`` (by distance when
    ``positions`` is given, else by index; ties: lower index first), and a link stays when both
    of its ends keep it, so the result is symmetric, a subgraph of ``adj``, and every degree is
    ``<= max_degree``. An agent with at most ``max_degree`` neighbours keeps them all (so the
    graph is unchanged when no degree exceeds the cap).

    Args:
        adj: Boolean symmetric adjacency ``[n, n]`` (diagonal ignored).
        max_degree: The cap, a Python int ``>= 1`` (static).
        positions: Optional agent positions ``[n, 2]`` (nearest first).

    Returns:
        The capped adjacency, ``[n, n]``, symmetric with a ``False`` diagonal.

    Raises:
        ValueError: If ``max_degree`` is not an int ``>= 1``.
    """
    if isinstance(max_degree, bool) or not isinstance(max_degree, numbers.Integral):
        raise ValueError(f"max_degree must be an int >= 1, got {max_degree!r}")
    if max_degree < 1:
        raise ValueError(f"max_degree must be an int >= 1, got {max_degree!r}")
    adj = jnp.asarray(adj, dtype=bool)
    n = adj.shape[0]
    adj = adj & ~jnp.eye(n, dtype=bool)
    if max_degree >= n - 1:
        return adj
    if positions is None:
        score = jnp.broadcast_to(jnp.arange(n, dtype=jnp.float32), (n, n))
    else:
        p = jnp.asarray(positions)
        score = jnp.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    # rank of j among i's neighbours: non-neighbours last, then nearest, then lower index
    order = jnp.lexsort((jnp.broadcast_to(jnp.arange(n), (n, n)), score, ~adj), axis=-1)
    rank = jnp.argsort(order, axis=-1)
    keep = adj & (rank < max_degree)
    return keep & keep.T


def degrees(adj: Bool[Array, "n n"]) -> Int[Array, " n"]:
    """Degrees ``d(i) = |N(i)| = sum_{j != i} A_ij`` (the diagonal is ignored)."""
    adj = _strip_diagonal(adj)
    return jnp.sum(adj, axis=1, dtype=jnp.int32)


def consensus_weights(adj: Bool[Array, "n n"], kind: str = "paper") -> Float[Array, "n n"]:
    """Consensus weight matrix supported on ``N(i) ∪ {i}``.

    * ``"paper"`` (the paper's eq. (consensus)): ``w_ij = 1 / (1 + d(i))`` for
      ``j in N(i) ∪ {i}``, else 0. Row-stochastic but, on an irregular graph, not column
      stochastic; on a connected graph ``W^L -> 1 pi^T`` with ``pi_j ∝ 1 + d(j)``, so the
      iteration converges to the ``(1 + d)``-weighted network average, not the plain average.
    * ``"metropolis"``: ``w_ij = 1 / (1 + max(d(i), d(j)))`` for ``j in N(i)``,
      ``w_ii = 1 - sum_{j in N(i)} w_ij``. Symmetric and doubly stochastic (for a symmetric
      ``adj``): on a connected graph it converges to the exact network average.

    Args:
        adj: Boolean adjacency, shape ``[n, n]`` (symmetric; the diagonal is ignored).
        kind: ``"paper"`` or ``"metropolis"``.

    Returns:
        Weights ``W``, shape ``[n, n]``, in the default float dtype; rows sum to 1.

    Raises:
        ValueError: If ``kind`` is not one of ``"paper"``, ``"metropolis"``.
    """
    if kind not in WEIGHT_KINDS:
        raise ValueError(f"kind must be one of {WEIGHT_KINDS}, got {kind!r}")
    adj = _strip_diagonal(adj)
    n = adj.shape[0]
    eye = jnp.eye(n, dtype=bool)
    deg = jnp.sum(adj, axis=1).astype(jnp.result_type(float))
    return weights_from_degrees(adj, deg, eye, kind)


def weights_from_degrees(
    adj: Bool[Array, "n n *batch"],
    deg: Float[Array, "n *batch"],
    eye: Bool[Array, "n n *batch"],
    kind: str,
    row_sum: Callable[[Array], Array] | None = None,
) -> Float[Array, "n n *batch"]:
    """The weights of :func:`consensus_weights` from the adjacency and the degrees (broadcasting).

    ``"paper"``: ``w_ij = 1 / (1 + d(i))`` on ``N(i) ∪ {i}``; ``"metropolis"``: ``w_ij = 1 / (1 +
    max(d(i), d(j)))`` on ``N(i)``, ``w_ii = 1 - sum_j w_ij``. The agent axes lead, any trailing
    axes are a batch (the fused Q kernel's ``[n, n, batch]``).

    Args:
        adj: Adjacency, diagonal false.
        deg: Degrees ``d(i)`` as floats.
        eye: The diagonal (broadcastable to ``adj``).
        kind: ``"paper"`` or ``"metropolis"`` (validated by :func:`consensus_weights`).
        row_sum: ``sum_j off[i, j]`` of the off-diagonal weights, over axis 1 (default
            ``jnp.sum``; the fused kernel adds the ``n`` terms one by one, faster on CPU).

    Returns:
        ``W``, rows summing to 1.
    """
    if kind == "paper":
        return jnp.where(adj | eye, 1.0 / (1.0 + deg[:, None]), 0.0)
    off = jnp.where(adj, 1.0 / (1.0 + jnp.maximum(deg[:, None], deg[None, :])), 0.0)
    total = jnp.sum(off, axis=1) if row_sum is None else row_sum(off)
    return off + jnp.where(eye, (1.0 - total)[:, None], 0.0)


def consensus_power(
    W: Float[Array, "n n *batch"],
    iterations: int,
    matmul: Callable[[Array, Array], Array] | None = None,
) -> Float[Array, "n n *batch"]:
    """``W^L`` for ``L = iterations >= 1``: ``A = W``, then ``A = W A`` ``L - 1`` times.

    ``matmul(W, A)`` is the product (default ``W @ A``); the fused Q kernel passes its batched
    element-wise one over ``[n, n, batch]`` arrays.
    """
    A = W
    for _ in range(iterations - 1):
        A = W @ A if matmul is None else matmul(W, A)
    return A


def link_losses(
    key: jax.Array, n: int, iterations: int, p_loss: float | Float[Array, ""]
) -> Bool[Array, "L n n"]:
    """Which links work in each of ``L`` consensus iterations (independent message loss).

    For every unordered pair ``i < j`` and iteration ``l`` one uniform ``u_lij`` is drawn; the
    link is lost, both ways, when ``u_lij < p_loss`` (so the result is exactly symmetric and the
    weights built on it stay symmetric). ``p_loss = 0`` keeps every link, ``p_loss = 1`` none.
    The diagonal is ``True`` (an agent always hears itself).

    Args:
        key: Key of this sensing step's losses.
        n: Number of agents.
        iterations: Number of consensus iterations ``L`` (static).
        p_loss: Loss probability per link and iteration, in ``[0, 1]`` (may be traced).

    Returns:
        ``up[l, i, j]``: the messages between ``i`` and ``j`` arrive in iteration ``l``,
        shape ``[L, n, n]``.
    """
    u = jax.random.uniform(key, (iterations, n, n))
    upper = jnp.triu(jnp.ones((n, n), dtype=bool), k=1)
    lost = (u < jnp.asarray(p_loss, u.dtype)) & upper
    return ~(lost | jnp.swapaxes(lost, -1, -2))


def dropout_active(
    time: Float[Array, ""], dropout: Sequence[tuple[int, float, float]], n: int
) -> Bool[Array, " n"]:
    """Agents in the network at ``time``.

    Agent ``i`` is out when some row ``(i, t0, t1)`` has ``t0 <= time < t1``.

    Args:
        time: The sensing instant (s).
        dropout: Rows ``(agent, t_start, t_end)``; the agent indices are Python ints (static),
            the times numbers or arrays (data).
        n: Number of agents.

    Returns:
        ``active [n]``, for :func:`proximity_graph`'s ``active``.
    """
    time = jnp.asarray(time)
    if not dropout:
        return jnp.ones((n,), dtype=bool)
    agent = jnp.asarray([row[0] for row in dropout], jnp.int32)
    t0 = jnp.stack([jnp.asarray(row[1], time.dtype) for row in dropout])
    t1 = jnp.stack([jnp.asarray(row[2], time.dtype) for row in dropout])
    out = (t0 <= time) & (time < t1)
    return ~jnp.any((agent[:, None] == jnp.arange(n)[None, :]) & out[:, None], axis=0)


def _strip_diagonal(adj: Bool[Array, "n n"]) -> Bool[Array, "n n"]:
    adj = jnp.asarray(adj, dtype=bool)
    return adj & ~jnp.eye(adj.shape[0], dtype=bool)
