"""Tracking metrics of a finished trial, in numpy: GOSPA components, label switches, fragments.

Post-processing of the arrays stored in a trial file (no JAX, no compile): ``jaxmtt report``,
``jaxmtt plot`` and ``jaxmtt export`` call these on every trial. Definitions (after the CLEAR MOT
metrics of Bernardin & Stiefelhagen 2008, the MOT "Frag" count of Li, Huang & Nevatia 2009 and
the SIAP track-continuity measures) are written in ``docs/metrics.md``.

* :func:`assignment` — the optimal rectangular linear assignment (Hungarian algorithm with
  potentials, exact, ``O(n^2 m)``), the numpy twin of :func:`jaxmtt.utils.assignment.
  linear_assignment`;
* :func:`gospa_parts` — GOSPA (``alpha = 2``) and its localisation, missed and false parts,
  with ``GOSPA^p = loc^p + (c^p / 2) (missed + false)``; OSPA of the same assignment;
* :func:`associate_labels` — which track label each target is associated with at each epoch
  (MOTA's correspondence rule: keep last epoch's label while it stays within the gate, assign
  the others optimally);
* :func:`continuity` — per target, the label switches and fragmentations of such a sequence;
* :func:`trial_metrics` — all of them for one trial, per agent (each agent's own picture).

Agents are UAV index ``i = 0 .. n-1`` in arrays (UAV ``i + 1`` for people, as in the figures).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from jaxtyping import Bool, Float, Int

#: Track status code of a confirmed track (``jaxmtt.types.CONFIRMED``, repeated to stay numpy).
_CONFIRMED = 2

#: Default gate (m) of the label association: a track farther than this from a target is not
#: its track (the ``held`` radius of :mod:`jaxmtt.metrics.held`).
GATE = 10.0


def assignment(cost: Float[np.ndarray, "n m"]) -> Int[np.ndarray, " n"]:
    """Optimal assignment of rows to columns: ``col[i]`` for row ``i`` (``-1``: left over).

    Minimises the total cost over matchings of maximal cardinality ``min(n, m)``, like
    ``scipy.optimize.linear_sum_assignment``. Shortest augmenting paths with row and column
    potentials (Kuhn-Munkres), on the transposed problem when there are more rows than columns.

    Args:
        cost: Finite costs ``[n, m]`` (either side may be 0).

    Returns:
        ``row_to_col [n]`` (int), ``-1`` for rows left unmatched when ``n > m``.
    """
    cost = np.asarray(cost, dtype=float)
    n, m = cost.shape
    if n == 0 or m == 0:
        return np.full(n, -1, dtype=int)
    if n > m:
        col_to_row = assignment(cost.T)
        out = np.full(n, -1, dtype=int)
        out[col_to_row] = np.arange(m)
        return out
    # rows 1..n, columns 1..m, index 0 is the virtual start (the e-maxx formulation)
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    match = np.zeros(m + 1, dtype=int)  # row matched to column j (0: none)
    way = np.zeros(m + 1, dtype=int)
    for i in range(1, n + 1):
        match[0] = i
        j0 = 0
        minv = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = match[j0]
            free = ~used[1:]
            cur = cost[i0 - 1] - u[i0] - v[1:]
            better = free & (cur < minv[1:])
            minv[1:] = np.where(better, cur, minv[1:])
            way[1:] = np.where(better, j0, way[1:])
            cand = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[match[used]] += delta
            v[used] -= delta
            minv[1:] = np.where(free, minv[1:] - delta, minv[1:])
            j0 = j1
            if match[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            match[j0] = match[j1]
            j0 = j1
    out = np.full(n, -1, dtype=int)
    for j in range(1, m + 1):
        if match[j]:
            out[match[j] - 1] = j - 1
    return out


class GospaParts(NamedTuple):
    """GOSPA (``alpha = 2``) of estimates ``X`` against truth ``Y``, with its parts.

    Attributes:
        gospa: ``(loc^p + (c^p / 2)(missed + false))^(1/p)`` (m).
        localisation: ``(sum of d^p over the assigned pairs with d < c)^(1/p)`` (m).
        missed: Targets without an estimate within ``c`` (count).
        false: Estimates without a target within ``c`` (count).
        ospa: OSPA of the same sets (m), from the same optimal assignment.
    """

    gospa: float
    localisation: float
    missed: int
    false: int
    ospa: float


def gospa_parts(
    x: Float[np.ndarray, "n d"], y: Float[np.ndarray, "m d"], *, c: float = 40.0, p: float = 2.0
) -> GospaParts:
    """GOSPA with ``alpha = 2`` and its localisation / missed / false parts, and OSPA.

    With the optimal assignment ``pi`` of ``min_pi sum min(c, ||x_i - y_pi(i)||)^p``, a pair
    closer than ``c`` is a localisation error, a pair at ``>= c`` counts as one missed target and
    one false estimate (Rahmathullah et al. 2017, Proposition 1), and each unassigned point is
    missed (a target) or false (an estimate).

    Args:
        x: Estimated positions (valid ones only).
        y: True positions (existing targets only).
        c: Cut-off (m), > 0.
        p: Order, >= 1.

    Returns:
        The :class:`GospaParts`.
    """
    x = np.asarray(x, dtype=float).reshape(-1, 2) if np.size(x) else np.zeros((0, 2))
    y = np.asarray(y, dtype=float).reshape(-1, 2) if np.size(y) else np.zeros((0, 2))
    n, m = len(x), len(y)
    d = np.sqrt(np.sum((x[:, None, :] - y[None, :, :]) ** 2, axis=-1))
    cut = np.minimum(d, c) ** p
    col = assignment(cut)
    rows = np.flatnonzero(col >= 0)
    dd = d[rows, col[rows]]
    close = dd < c
    loc_p = float(np.sum(dd[close] ** p))
    n_close = int(np.sum(close))
    missed, false = m - n_close, n - n_close
    g = (loc_p + 0.5 * c**p * (missed + false)) ** (1.0 / p)
    big = max(n, m)
    if big == 0:
        o = 0.0
    else:
        o = ((float(np.sum(cut[rows, col[rows]])) + c**p * abs(n - m)) / big) ** (1.0 / p)
    return GospaParts(float(g), loc_p ** (1.0 / p), missed, false, float(o))


def associate_labels(
    track_pos: Float[np.ndarray, "E T 2"],
    track_ok: Bool[np.ndarray, "E T"],
    track_label: Int[np.ndarray, "E T"],
    target_pos: Float[np.ndarray, "E K 2"],
    target_exists: Bool[np.ndarray, "E K"],
    *,
    gate: float = GATE,
) -> Int[np.ndarray, "E K"]:
    """The label of the track associated with each target at each epoch (``-1``: none).

    MOTA's correspondence rule (Bernardin & Stiefelhagen 2008): a target keeps the label it had
    at its last association while a valid track of that label lies within ``gate`` of it; the
    remaining targets and tracks are matched by the optimal assignment of distances, keeping the
    pairs closer than ``gate``.

    Args:
        track_pos: One agent's track positions at each epoch.
        track_ok: Which tracks count (normally ``status == CONFIRMED``).
        track_label: Track labels.
        target_pos: Target positions at the same instants.
        target_exists: Which targets exist.
        gate: Association distance (m), > 0.

    Returns:
        ``label[E, K]``.
    """
    E, K = target_exists.shape
    out = np.full((E, K), -1, dtype=int)
    last = np.full(K, -1, dtype=int)
    for e in range(E):
        d = np.sqrt(np.sum((target_pos[e][:, None, :] - track_pos[e][None, :, :]) ** 2, axis=-1))
        ok = track_ok[e][None, :] & target_exists[e][:, None] & (d < gate)
        taken = np.zeros(track_ok.shape[1], dtype=bool)
        for k in range(K):
            if last[k] < 0:
                continue
            same = np.flatnonzero(ok[k] & (track_label[e] == last[k]) & ~taken)
            if same.size:
                out[e, k] = last[k]
                taken[same[np.argmin(d[k, same])]] = True
        rows = np.flatnonzero((out[e] < 0) & target_exists[e])
        cols = np.flatnonzero(track_ok[e] & ~taken)
        if rows.size and cols.size:
            sub = np.where(ok[np.ix_(rows, cols)], d[np.ix_(rows, cols)], gate)
            col = assignment(sub)
            for r, j in zip(rows, col, strict=True):
                if j >= 0 and ok[r, cols[j]]:
                    out[e, r] = track_label[e, cols[j]]
        last = np.where(out[e] >= 0, out[e], last)
    return out


def continuity(
    labels: Int[np.ndarray, "E K"],
) -> tuple[Int[np.ndarray, " K"], Int[np.ndarray, " K"]]:
    """Label switches and fragmentations of each target's association sequence.

    * **Label switch** (MOTA's mismatch, "ID switch"): an epoch at which a target is associated
      with a label other than the one of its previous association (epochs without association
      in between do not reset it).
    * **Fragmentation** (MOT "Frag"): an interruption of a target's association between its
      first and its last associated epoch, i.e. a change from associated to not associated
      that is followed by a later association (whatever its label).

    Args:
        labels: Output of :func:`associate_labels` (``-1``: not associated).

    Returns:
        ``(switches [K], fragmentations [K])``.
    """
    labels = np.asarray(labels)
    E, K = labels.shape
    switches = np.zeros(K, dtype=int)
    frags = np.zeros(K, dtype=int)
    for k in range(K):
        seq = labels[:, k]
        hit = np.flatnonzero(seq >= 0)
        if hit.size == 0:
            continue
        ids = seq[hit]
        switches[k] = int(np.sum(ids[1:] != ids[:-1]))
        frags[k] = int(np.sum(np.diff(hit) > 1))
    return switches, frags


class TrialMetrics(NamedTuple):
    """Tracking metrics of one trial, per epoch and per agent (``E`` epochs, ``n`` agents).

    Attributes:
        gospa: GOSPA (m) ``[E, n]``.
        localisation: Its localisation part (m) ``[E, n]``.
        missed: Missed targets ``[E, n]``.
        false: False tracks ``[E, n]``.
        ospa: OSPA (m) ``[E, n]`` from the same assignment (equals the stored ``ospa``).
        switches: Label switches per target ``[n, K]``.
        fragmentations: Fragmentations per target ``[n, K]``.
    """

    gospa: np.ndarray
    localisation: np.ndarray
    missed: np.ndarray
    false: np.ndarray
    ospa: np.ndarray
    switches: np.ndarray
    fragmentations: np.ndarray


#: The trial-file arrays :func:`trial_metrics` reads.
METRIC_ARRAYS = ("truth_pos", "truth_exists", "tracks_mean", "tracks_status", "tracks_label")


def trial_metrics(
    arrays: dict[str, np.ndarray],
    steps_per_epoch: int,
    *,
    c: float = 40.0,
    p: float = 2.0,
    gate: float = GATE,
) -> TrialMetrics:
    """GOSPA, OSPA and track continuity of one trial, for each agent's confirmed tracks.

    Each agent is scored on its own post-consensus picture at the end of each epoch (epoch
    ``e`` ends at sensing instant ``(e + 1) * steps_per_epoch``), as the stored OSPA is; fleet
    values are the means over agents.

    Args:
        arrays: A trial file's arrays (at least :data:`METRIC_ARRAYS`).
        steps_per_epoch: Sensing steps per epoch (``scenario.sim.steps_per_epoch``).
        c: GOSPA/OSPA cut-off (m).
        p: GOSPA/OSPA order.
        gate: Association gate of the continuity metrics (m).

    Returns:
        The :class:`TrialMetrics`.
    """
    pos = np.asarray(arrays["tracks_mean"])[..., :2]  # [E, n, T, 2]
    ok = np.asarray(arrays["tracks_status"]) == _CONFIRMED
    lab = np.asarray(arrays["tracks_label"])
    E, n = ok.shape[:2]
    ends = steps_per_epoch * (np.arange(E) + 1)
    tp = np.asarray(arrays["truth_pos"])[ends]
    tx = np.asarray(arrays["truth_exists"])[ends].astype(bool)
    K = tx.shape[1]
    parts = np.zeros((5, E, n))
    switches = np.zeros((n, K), dtype=int)
    frags = np.zeros((n, K), dtype=int)
    for i in range(n):
        for e in range(E):
            parts[:, e, i] = gospa_parts(pos[e, i][ok[e, i]], tp[e][tx[e]], c=c, p=p)
        labels = associate_labels(pos[:, i], ok[:, i], lab[:, i], tp, tx, gate=gate)
        switches[i], frags[i] = continuity(labels)
    g, loc, missed, false, o = parts
    return TrialMetrics(g, loc, missed, false, o, switches, frags)
