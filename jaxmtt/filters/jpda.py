"""Joint probabilistic data association (JPDA): gating, association probabilities, update.

The pieces follow Stone Soup's vocabulary:

* **hypothesiser** -- :func:`gate` (validation gate and Gaussian measurement likelihoods) and
  :func:`association_log_weights` (the single-target association weights of Bar-Shalom's
  parametric JPDA, the same weights as Stone Soup's ``PDAHypothesiser``);
* **associator** -- :func:`marginals_exact` (exact JPDA marginals by dynamic programming over
  subsets, the result of Stone Soup's ``JPDA``/``JPDAwithEHM``) and :func:`marginals_lbp`
  (loopy belief propagation, Stone Soup's ``JPDAwithLBP``); :func:`association_probabilities`
  chains hypothesiser and associator;
* **updater** -- :func:`jpda_update`, the Kalman update of one track with the combined
  innovation, which equals Stone Soup's ``KalmanUpdater`` on every hypothesis followed by
  ``gm_reduce_single`` of the weighted posterior mixture.

All kernels are pure functions on fixed-shape, padded arrays (``T`` track slots by ``M``
measurement slots) with validity masks. None of them calls ``jax.jit``; all of them work under
``jax.jit`` and ``jax.vmap`` (e.g. over agents). Shapes and the settings documented as static
(``dim``, ``method``, ``iterations``, the probabilities) are plain Python values.

See ``docs/jpda.md`` for the derivations, the cost of the exact method and the measured error
of loopy belief propagation.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxmtt.config import TrackerConfig, check_field
from jaxmtt.config.choices import ASSOCIATIONS, EXACT_JPDA_MAX
from jaxmtt.utils.linalg import NEG_INF, psd_solve, symmetrize

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

__all__ = [
    "EXACT_HARD_LIMIT",
    "MAX_EXACT_MEASUREMENTS",
    "association_log_weights",
    "association_probabilities",
    "gate",
    "gate_threshold",
    "jpda_update",
    "marginals_exact",
    "marginals_lbp",
]

#: Largest size of the enumerated side (``min(T, M)``, normally the measurement count ``M``) for
#: which the exact method is recommended and tested against brute-force enumeration. Its
#: tables hold ``2**12 = 4096`` log-weights per scanned row.
MAX_EXACT_MEASUREMENTS = 12

#: Hard limit on ``min(T, M)`` for ``method='exact'`` (the tables grow as ``2**min(T, M)``);
#: larger problems raise ``ValueError`` at trace time -- use ``method='lbp'`` for them.
EXACT_HARD_LIMIT = EXACT_JPDA_MAX

_METHODS = ASSOCIATIONS
_LOG_2PI = math.log(2.0 * math.pi)


# --------------------------------------------------------------------------------------------
# Parameter validation (plain Python, before anything is traced): the configuration's declared
# checks. A JAX array is a scenario's number passed as data (``jaxmtt.numbers``), validated by
# the configuration: passed through.
# --------------------------------------------------------------------------------------------


def _tracker_value(name: str, value: float) -> float:
    """``tracker.<name>``'s declared check (its range is written once, in the configuration)."""
    return check_field(TrackerConfig, name, value, owner="jpda")


def _log(x):
    """``log`` of a Python number in float64 (as before), of an array in its dtype."""
    return jnp.log(x) if isinstance(x, jax.Array) else math.log(x)


def _log1p(x):
    """``log1p`` of a Python number in float64, of an array in its dtype."""
    return jnp.log1p(x) if isinstance(x, jax.Array) else math.log1p(x)


def _check_iterations(iterations: int) -> int:
    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    return int(iterations)


# --------------------------------------------------------------------------------------------
# Hypothesiser: gate and weights
# --------------------------------------------------------------------------------------------


def _chi2_cdf(x: float, dim: int) -> float:
    """Chi-square CDF ``P(dim/2, x/2)`` by the recurrence of the regularised lower gamma."""
    y = 0.5 * x
    if dim % 2 == 0:
        a, p = 1.0, -math.expm1(-y)  # P(1, y)
    else:
        a, p = 0.5, math.erf(math.sqrt(y))  # P(1/2, y)
    # P(a + 1, y) = P(a, y) - y^a e^{-y} / Gamma(a + 1)
    while a < 0.5 * dim - 1e-9:
        p -= math.exp(a * math.log(y) - y - math.lgamma(a + 1.0)) if y > 0 else 0.0
        a += 1.0
    return min(max(p, 0.0), 1.0)


@lru_cache(maxsize=256)
def _chi2_ppf(p: float, dim: int) -> float:
    lo, hi = 0.0, max(1.0, 2.0 * dim)
    while _chi2_cdf(hi, dim) < p:
        hi *= 2.0
    for _ in range(200):  # bisection to float precision
        mid = 0.5 * (lo + hi)
        if _chi2_cdf(mid, dim) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


def gate_threshold(p_g: float, dim: int = 2) -> float:
    r"""Validation-gate threshold: the ``p_g`` quantile of the chi-square law with ``dim`` dof.

    A measurement ``z`` is validated for a track when its squared Mahalanobis distance
    :math:`d^2 = (z - \hat z)^T S^{-1} (z - \hat z) \le \gamma` with
    :math:`P(\chi^2_{dim} \le \gamma) = P_G`. For ``dim = 2`` this is the closed form
    :math:`\gamma = -2 \ln(1 - P_G)`; other dimensions use the regularised incomplete gamma
    function (pure Python, no SciPy), accurate to about 1e-12 relative.

    Args:
        p_g: Gate probability :math:`P_G`, in the open interval (0, 1).
        dim: Measurement dimension, an integer >= 1.

    Returns:
        The threshold :math:`\gamma` as a Python float (a JAX array when ``p_g`` is one: a
        scenario's number passed as data, ``dim = 2`` only).

    Raises:
        ValueError: If ``p_g`` is outside (0, 1) or ``dim`` is not a positive integer.
    """
    if isinstance(p_g, jax.Array) and dim == 2:  # a number passed as data (validated upstream)
        return -2.0 * jnp.log1p(-p_g)
    p = _tracker_value("p_g", p_g)
    if isinstance(dim, bool) or int(dim) != dim or dim < 1:
        raise ValueError(f"dim must be an integer >= 1, got {dim!r}")
    dim = int(dim)
    if dim == 2:
        return -2.0 * math.log1p(-p)
    return _chi2_ppf(p, dim)


def gate(
    z_pred: Float[Array, "T 2"],
    S: Float[Array, "T 2 2"],
    z: Float[Array, "M 2"],
    track_valid: Bool[Array, " T"],
    meas_valid: Bool[Array, " M"],
    threshold: float,
) -> tuple[Bool[Array, "T M"], Float[Array, "T M"]]:
    r"""Ellipsoidal validation gate and Gaussian log-likelihoods for every track/measurement pair.

    .. math::

        \nu_{tj} = z_j - \hat z_t, \qquad d^2_{tj} = \nu_{tj}^T S_t^{-1} \nu_{tj}, \qquad
        \log \ell_{tj} = \log \mathcal N(z_j; \hat z_t, S_t)
            = -\tfrac12 d^2_{tj} - \log 2\pi - \tfrac12 \log\det S_t ,

    and ``gated[t, j] = (d^2_{tj} <= threshold) & track_valid[t] & meas_valid[j]``.
    The 2x2 algebra is in closed form. Padding (invalid tracks or measurements) is replaced by
    harmless values before any arithmetic, so padded rows may hold anything, NaN included;
    ``log_lik`` is ``NEG_INF`` on every pair that involves padding.

    Args:
        z_pred: Predicted measurements :math:`\hat z_t = H \hat x_t`, shape ``[T, 2]``.
        S: Innovation covariances :math:`S_t = H P_t H^T + R_t` (SPD), shape ``[T, 2, 2]``.
        z: Measurements, shape ``[M, 2]``.
        track_valid: Which track slots are occupied, shape ``[T]``.
        meas_valid: Which measurement slots are real, shape ``[M]``.
        threshold: Gate threshold :math:`\gamma` (see :func:`gate_threshold`).

    Returns:
        ``(gated, log_lik)`` with shapes ``[T, M]``.
    """
    dtype = jnp.result_type(z_pred, S, z)
    tv = track_valid.astype(bool)
    mv = meas_valid.astype(bool)
    eye = jnp.eye(2, dtype=dtype)
    S = jnp.where(tv[:, None, None], symmetrize(S.astype(dtype)), eye)
    z_pred = jnp.where(tv[:, None], z_pred.astype(dtype), 0.0)
    z = jnp.where(mv[:, None], z.astype(dtype), 0.0)

    a, b, c = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
    det = jnp.maximum(a * c - b * b, jnp.finfo(dtype).tiny)
    nu = z[None, :, :] - z_pred[:, None, :]  # [T, M, 2]
    n0, n1 = nu[..., 0], nu[..., 1]
    d2 = (c[:, None] * n0 * n0 - 2.0 * b[:, None] * n0 * n1 + a[:, None] * n1 * n1) / det[:, None]
    both = tv[:, None] & mv[None, :]
    log_lik = -0.5 * d2 - _LOG_2PI - 0.5 * jnp.log(det)[:, None]
    log_lik = jnp.where(both, log_lik, NEG_INF)
    gated = both & (d2 <= threshold)
    return gated, log_lik


def association_log_weights(
    log_lik: Float[Array, "T M"],
    gated: Bool[Array, "T M"],
    track_valid: Bool[Array, " T"],
    *,
    p_d: float,
    p_g: float,
    clutter_density: float,
) -> Float[Array, "T M1"]:
    r"""Single-target association log-weights of parametric JPDA (Stone Soup's PDAHypothesiser).

    With Poisson clutter of spatial density :math:`\lambda`, the posterior probability of a
    joint association event :math:`\theta` (each track takes at most one measurement, each
    measurement at most one track) is proportional to the product of per-track weights

    .. math::

        w_{t0} = 1 - P_D P_G, \qquad
        w_{tj} = \frac{P_D\, \mathcal N(z_j; \hat z_t, S_t)}{\lambda}
            \quad (j \ge 1,\ z_j \text{ gated}), \qquad w_{tj} = 0 \text{ otherwise},

    i.e. the clutter likelihood :math:`\lambda` of every measurement is divided out. **P_G
    convention:** :math:`P_G` appears only in the missed-detection weight; the detection weight
    uses the untruncated Gaussian. (The gate-truncated density :math:`\mathcal N / P_G` times
    the probability :math:`P_D P_G` of a detection inside the gate gives the same
    :math:`P_D \mathcal N`.) This is exactly Stone Soup's ``PDAHypothesiser`` with
    ``clutter_spatial_density`` set, so the probabilities agree with its ``JPDA``.

    Invalid track slots get :math:`\log w_{t0} = 0` and ``NEG_INF`` elsewhere: they are then
    "missed" in every joint event with weight one and change no other marginal.

    Args:
        log_lik: :math:`\log \mathcal N(z_j; \hat z_t, S_t)`, shape ``[T, M]`` (see :func:`gate`).
        gated: Validated pairs, shape ``[T, M]``.
        track_valid: Occupied track slots, shape ``[T]``.
        p_d: Detection probability :math:`P_D \in (0, 1]` (static).
        p_g: Gate probability :math:`P_G \in (0, 1)` (static).
        clutter_density: Clutter spatial density :math:`\lambda` per unit measurement
            volume, in [1e-12, 1e3] (``tracker.clutter_density``'s declared range; static).

    Returns:
        ``log_w`` of shape ``[T, M + 1]``; column 0 is the missed-detection hypothesis.

    Raises:
        ValueError: If a parameter is outside its range.
    """
    p_d = _tracker_value("p_d", p_d)
    p_g = _tracker_value("p_g", p_g)
    lam = _tracker_value("clutter_density", clutter_density)
    dtype = jnp.result_type(log_lik, jnp.float32)
    tv = track_valid.astype(bool)
    ok = gated.astype(bool) & tv[:, None]
    det = jnp.where(ok, _log(p_d) - _log(lam) + log_lik.astype(dtype), NEG_INF)
    det = jnp.maximum(det, NEG_INF)  # keep NEG_INF-ish entries from drifting
    missed = jnp.where(tv, _log1p(-p_d * p_g), 0.0).astype(dtype)
    return jnp.concatenate([missed[:, None], det.astype(dtype)], axis=1)


# --------------------------------------------------------------------------------------------
# Associator: exact marginals by dynamic programming over subsets
# --------------------------------------------------------------------------------------------


@lru_cache(maxsize=32)
def _subset_bits(k: int) -> np.ndarray:
    """``bits[i, s]`` = item ``i`` is in subset ``s`` (bit ``i`` of ``s``), shape ``[k, 2^k]``."""
    s = np.arange(2**k, dtype=np.int64)
    return ((s[None, :] >> np.arange(k, dtype=np.int64)[:, None]) & 1).astype(bool)


def _subset_logz(log_empty: Float[Array, " N"], log_pair: Float[Array, "N K"]) -> Float[Array, ""]:
    r"""Log partition function of partial one-to-one matchings, by DP over subsets of K items.

    Scans the ``N`` rows; the table ``f[s]`` (``2**K`` entries, bit ``i`` of ``s`` set = item
    ``i`` used) is the log of the total weight of all matchings of the rows seen so far that use
    exactly the item set ``s``:

    .. math::

        f_0 = \log \delta_{s,\emptyset}, \qquad
        f_{n+1}[s] = \operatorname{logsumexp}\Big(f_n[s] + e_n,\;
            \big\{ f_n[s - 2^i] + a_{n i} \big\}_{i \in s}\Big),

    and :math:`\log Z = \operatorname{logsumexp}_s f_N[s]`. Only positive terms are added.
    For ``i`` in ``s``, ``s \ {i} = s - 2^i``, so the ``K`` predecessor tables are the table
    shifted by ``2^i`` (equal-shaped slices of a ``NEG_INF``-padded copy, masked by the static
    numpy bit table): no gathers, whose transpose (a scatter-add) is slow on CPU.
    """
    k = log_pair.shape[1]
    n = 2**k
    bits = jnp.asarray(_subset_bits(k))
    dtype = log_pair.dtype
    f0 = jnp.full((n,), NEG_INF, dtype=dtype).at[0].set(0.0)

    def step(f, row):
        e, a = row
        padded = jnp.concatenate([jnp.full((n,), NEG_INF, dtype=dtype), f])
        shifted = jnp.stack([lax.dynamic_slice_in_dim(padded, n - 2**i, n) for i in range(k)])
        take = jnp.where(bits, shifted + a[:, None], NEG_INF)  # [K, 2^K]
        f_new = jax.nn.logsumexp(jnp.concatenate([(f + e)[None, :], take], axis=0), axis=0)
        return jnp.maximum(f_new, NEG_INF), None

    f, _ = lax.scan(step, f0, (log_empty, log_pair))
    return jax.nn.logsumexp(f)


def _log_partition(log_w: Float[Array, "T M1"]) -> Float[Array, ""]:
    """``log Z`` of the joint association events; the DP enumerates subsets of the smaller side."""
    t, m1 = log_w.shape
    m = m1 - 1
    if m == 0 or t == 0:
        return jnp.sum(log_w[:, 0])
    if m <= t:
        # scan tracks, subsets of used measurements: cost T (M + 1) 2^M
        return _subset_logz(log_w[:, 0], log_w[:, 1:])
    # scan measurements, subsets of detected tracks (weights relative to "missed"):
    # w(theta) = prod_t w_t0 * prod_{(t, j) in theta} w_tj / w_t0; cost M (T + 1) 2^T
    ratio = jnp.maximum(log_w[:, 1:] - log_w[:, :1], NEG_INF)
    zeros = jnp.zeros((m,), dtype=log_w.dtype)
    return jnp.sum(log_w[:, 0]) + _subset_logz(zeros, ratio.T)


def marginals_exact(log_w: Float[Array, "T M1"]) -> Float[Array, "T M1"]:
    r"""Exact JPDA marginal association probabilities.

    A joint event :math:`\theta` assigns every track :math:`t` either "missed" (:math:`j = 0`)
    or one measurement :math:`j \ge 1`, no measurement to two tracks; its probability is
    :math:`p(\theta) = Z^{-1} \prod_t w_{t\theta(t)}`. The marginals are

    .. math::

        \beta_{tj} = \sum_{\theta:\ \theta(t) = j} p(\theta)
            = \frac{\partial \log Z}{\partial \log w_{tj}} ,

    so they are computed as ONE reverse-mode gradient of :math:`\log Z`. :math:`\log Z` comes
    from a dynamic programme over the subsets of used measurements, scanned over tracks
    (``lax.scan``) in log space with ``logaddexp`` -- only positive terms are added, nothing is
    subtracted. When there are fewer track slots than measurement slots the roles swap (subsets
    of detected tracks, scanned over measurements), so the cost is
    :math:`O(\max(T, M) \cdot \min(T, M) \cdot 2^{\min(T, M)})`, independent of the number of
    joint events. The subset bit table is precomputed with numpy from the static shape.

    Args:
        log_w: Association log-weights, shape ``[T, M + 1]``, column 0 = missed detection
            (see :func:`association_log_weights`); impossible pairs hold ``NEG_INF``.

    Returns:
        ``beta`` of shape ``[T, M + 1]``; every row sums to one (invalid track slots, with
        ``log_w = [0, NEG_INF, ...]``, give ``[1, 0, ..., 0]``).

    Raises:
        ValueError: If ``min(T, M)`` exceeds :data:`EXACT_HARD_LIMIT` (static shape check).
    """
    t, m1 = log_w.shape
    k = min(t, m1 - 1)
    if k > EXACT_HARD_LIMIT:
        raise ValueError(
            f"method='exact' enumerates 2**min(T, M) subsets; min(T, M) = {k} exceeds the hard "
            f"limit {EXACT_HARD_LIMIT} (tested up to MAX_EXACT_MEASUREMENTS = "
            f"{MAX_EXACT_MEASUREMENTS}); use method='lbp'"
        )
    log_w = jnp.asarray(log_w)
    if not jnp.issubdtype(log_w.dtype, jnp.floating):
        log_w = log_w.astype(jnp.float32)
    beta = jax.grad(_log_partition)(log_w)
    return jnp.clip(beta, 0.0, 1.0)


# --------------------------------------------------------------------------------------------
# Associator: loopy belief propagation
# --------------------------------------------------------------------------------------------


def _loo_log1p_sum_exp(a: Float[Array, "A B"], axis: int) -> Float[Array, "A B"]:
    r"""Leave-one-out :math:`\log(1 + \sum_{k \ne i} e^{a_k})` along ``axis``, no subtraction.

    Broadcasts to ``[..., n, n]`` with the diagonal masked to ``NEG_INF`` (plus a zero entry for
    the "1"), so the sum is exact even when one term dominates; O(n^2) element-wise work per
    row, which beats prefix/suffix ``cumlogsumexp`` on CPU for the sizes of a tracker.
    """
    a = jnp.moveaxis(a, axis, -1)  # [..., n]
    n = a.shape[-1]
    off_diag = ~np.eye(n, dtype=bool)
    b = jnp.where(off_diag, a[..., None, :], NEG_INF)  # [..., i, k]: a_k for k != i
    b = jnp.concatenate([jnp.zeros_like(b[..., :1]), b], axis=-1)
    return jnp.moveaxis(jax.nn.logsumexp(b, axis=-1), -1, axis)


def marginals_lbp(
    log_w: Float[Array, "T M1"], *, iterations: int = 20, max_rows: int = 0
) -> Float[Array, "T M1"]:
    r"""Approximate JPDA marginals by loopy belief propagation (Williams & Lau 2014).

    With the likelihood ratios :math:`\ell_{tj} = w_{tj} / w_{t0}` (Stone Soup's
    ``JPDAwithLBP._calc_likelihood_matrix``), messages start at :math:`\nu_{tj} = 1` and each
    of the ``iterations`` sweeps computes, in this order,

    .. math::

        \mu_{tj} = \frac{\ell_{tj}}{1 + \sum_{j' \ne j} \ell_{tj'} \nu_{tj'}}, \qquad
        \nu_{tj} = \frac{1}{1 + \sum_{t' \ne t} \mu_{t'j}} ;

    the beliefs are :math:`\beta_{t0} \propto 1`, :math:`\beta_{tj} \propto \ell_{tj}\nu_{tj}`,
    normalised over the row. This is Stone Soup's
    ``JPDAwithLBP._loopy_belief_propagation`` with a fixed number of sweeps in place of its
    convergence test (which, with its default ``delta = 0.001``, stops near the fixed point).
    Everything runs in log space (leave-one-out sums over masked ``[n, n]`` blocks, no
    subtraction), so very large likelihood ratios do not overflow in float32. Cost
    ``O(iterations * T * M * (T + M))``.

    LBP is not exact: on tightly coupled problems (two tracks both close to two measurements
    with large likelihood ratios) it can be off by ~0.25 in a marginal (see ``docs/jpda.md``).

    Rows with no gated measurement (every ``log_w[t, j >= 1]`` at ``NEG_INF``: empty slots,
    tracks far from every measurement) take part in no message: their beliefs are
    ``(1, 0, ..., 0)`` and their terms in the other rows' sums are exact zeros. With
    ``max_rows = K`` the sweeps compute the messages of the first ``K`` rows that have a gated
    measurement only (the others get ``(1, 0, ..., 0)``), and of all rows when more than ``K``
    have one, at about ``K / T`` of the cost for a table of mostly idle slots. Every sum keeps
    its terms and their order, so the beliefs are the same up to float32 rounding (XLA may
    split a reduction over a row differently in an array of another shape): with at most two
    terms in every sum, as in the ``swarm``'s scans, bit for bit (its trial files did not
    change; ``benchmarks/README.md``).

    Args:
        log_w: Association log-weights, shape ``[T, M + 1]`` (column 0 = missed detection).
        iterations: Number of message-passing sweeps (static, integer >= 0; 0 gives the
            independent per-track PDA probabilities).
        max_rows: Rows the sweeps run on when no more have a gated measurement (static;
            0, or at least ``T``: all rows).

    Returns:
        ``beta`` of shape ``[T, M + 1]``, rows summing to one.

    Raises:
        ValueError: If ``iterations`` is not a non-negative integer.
    """
    iterations = _check_iterations(iterations)
    log_w = jnp.asarray(log_w)
    if not jnp.issubdtype(log_w.dtype, jnp.floating):
        log_w = log_w.astype(jnp.float32)
    m = log_w.shape[1] - 1
    if m == 0:
        return jnp.ones_like(log_w)
    log_l = jnp.maximum(log_w[:, 1:] - log_w[:, :1], NEG_INF)  # [T, M]

    def beliefs(log_l):
        def sweep(_, log_nu):
            log_mu = log_l - _loo_log1p_sum_exp(log_l + log_nu, axis=1)
            return -_loo_log1p_sum_exp(log_mu, axis=0)

        log_nu = lax.fori_loop(0, iterations, sweep, jnp.zeros_like(log_l))
        logits = jnp.concatenate(
            [jnp.zeros_like(log_l[:, :1]), jnp.maximum(log_l + log_nu, NEG_INF)], axis=1
        )
        return jax.nn.softmax(logits, axis=1)

    t_cap = log_l.shape[0]
    if not 0 < max_rows < t_cap:
        return beliefs(log_l)
    active = jnp.any(log_l > NEG_INF, axis=1)
    rows = jnp.argsort(~active, stable=True)[:max_rows]  # the active rows first, in order
    log_l_rows = log_l[rows]  # [K, M]
    others = rows[:, None] != jnp.arange(t_cap)[None, :]  # [K, T]: t' != t

    def sweep_rows(_, log_nu):
        # The sweep of the active rows only. The idle rows' messages are exactly those of the
        # full sweep: log_mu = NEG_INF - 0 = NEG_INF (the float32 sum absorbs the 0), and their
        # log_nu, of moderate size, vanishes in NEG_INF + log_nu. Each active row's sums run
        # over the same T + 1 (measurement sums: M + 1) terms in the same order as in the full
        # sweep.
        log_mu = log_l_rows - _loo_log1p_sum_exp(log_l_rows + log_nu, axis=1)  # [K, M]
        full_mu = jnp.full_like(log_l, NEG_INF).at[rows].set(log_mu)  # [T, M]
        b = jnp.where(others[None, :, :], full_mu.T[:, None, :], NEG_INF)  # [M, K, T]
        b = jnp.concatenate([jnp.zeros_like(b[..., :1]), b], axis=-1)
        return -jax.nn.logsumexp(b, axis=-1).T  # [K, M]

    log_nu = lax.fori_loop(0, iterations, sweep_rows, jnp.zeros_like(log_l_rows))
    logits = jnp.concatenate(
        [jnp.zeros_like(log_l_rows[:, :1]), jnp.maximum(log_l_rows + log_nu, NEG_INF)], axis=1
    )
    idle = jnp.zeros_like(log_w).at[:, 0].set(1.0)
    part = idle.at[rows].set(jax.nn.softmax(logits, axis=1))

    # All rows only when the selection missed an active one: a while_loop of at most one pass,
    # not a cond, so that under vmap (over agents) it runs only if some agent needs it.
    def every_row(state):
        return beliefs(jnp.where(state[1], NEG_INF, log_l)), jnp.asarray(True)

    fits = jnp.sum(active) <= max_rows
    return lax.while_loop(lambda s: ~s[1], every_row, (part, fits))[0]


def association_probabilities(
    log_lik: Float[Array, "T M"],
    gated: Bool[Array, "T M"],
    track_valid: Bool[Array, " T"],
    *,
    p_d: float,
    p_g: float,
    clutter_density: float,
    method: str = "exact",
    lbp_iterations: int = 20,
    lbp_rows: int = 0,
) -> Float[Array, "T M1"]:
    r"""JPDA marginal association probabilities :math:`\beta_{tj}` (hypothesiser + associator).

    :func:`association_log_weights` followed by :func:`marginals_exact` (``method='exact'``,
    the default) or :func:`marginals_lbp` (``method='lbp'``).

    Args:
        log_lik: Gaussian log-likelihoods, shape ``[T, M]`` (see :func:`gate`).
        gated: Validated pairs, shape ``[T, M]``.
        track_valid: Occupied track slots, shape ``[T]``.
        p_d: Detection probability in (0, 1] (static).
        p_g: Gate probability in (0, 1) (static).
        clutter_density: Clutter spatial density in [1e-12, 1e3] (static).
        method: ``'exact'`` or ``'lbp'`` (static).
        lbp_iterations: Number of LBP sweeps when ``method='lbp'`` (static).
        lbp_rows: :func:`marginals_lbp`'s ``max_rows`` (static; 0: every row).

    Returns:
        ``beta`` of shape ``[T, M + 1]``, column 0 = missed detection, rows summing to one.

    Raises:
        ValueError: If a parameter is outside its range or ``method`` is unknown.
    """
    if method not in _METHODS:
        raise ValueError(f"method must be one of {_METHODS}, got {method!r}")
    lbp_iterations = _check_iterations(lbp_iterations)
    log_w = association_log_weights(
        log_lik, gated, track_valid, p_d=p_d, p_g=p_g, clutter_density=clutter_density
    )
    if method == "exact":
        return marginals_exact(log_w)
    return marginals_lbp(log_w, iterations=lbp_iterations, max_rows=lbp_rows)


# --------------------------------------------------------------------------------------------
# Updater
# --------------------------------------------------------------------------------------------


def jpda_update(
    mean: Float[Array, " 4"],
    cov: Float[Array, "4 4"],
    z: Float[Array, "M 2"],
    beta: Float[Array, " M1"],
    R: Float[Array, "2 2"],
    H: Float[Array, "2 4"],
) -> tuple[Float[Array, " 4"], Float[Array, "4 4"]]:
    r"""JPDA (PDA) Kalman update of ONE track with the combined innovation; vmap over tracks.

    .. math::

        S = H P H^T + R, \quad K = P H^T S^{-1}, \quad \nu_j = z_j - H x, \quad
        \nu = \sum_{j \ge 1} \beta_j \nu_j, \quad x^+ = x + K \nu,

        P^+ = \beta_0 P + (1 - \beta_0) P_c + K \Big(\sum_{j \ge 1} \beta_j \nu_j \nu_j^T
            - \nu \nu^T\Big) K^T,

    with :math:`P_c = (I - KH) P (I - KH)^T + K R K^T` the Joseph-form updated covariance.
    This is the moment-matched single Gaussian of the mixture
    :math:`\beta_0 \mathcal N(x, P) + \sum_j \beta_j \mathcal N(x + K\nu_j, P_c)`, i.e. Stone
    Soup's ``KalmanUpdater`` on every hypothesis followed by ``gm_reduce_single``. The spread
    term is evaluated in the centred form
    :math:`\sum_{j \ge 1} \beta_j (\nu_j - \nu)(\nu_j - \nu)^T + \beta_0 \nu\nu^T` (equal when
    :math:`\sum_{j \ge 0} \beta_j = 1`, and positive semi-definite term by term, which keeps
    float32 results PD). The result is symmetrised. Measurements with :math:`\beta_j = 0`
    (padding, gated out) are ignored, even if their rows hold NaN.

    Args:
        mean: Predicted state :math:`x`, shape ``[4]``.
        cov: Predicted covariance :math:`P`, shape ``[4, 4]``.
        z: Measurements, shape ``[M, 2]``.
        beta: This track's association probabilities, shape ``[M + 1]`` (index 0 = missed).
        R: Measurement noise covariance of this track (at its predicted position), ``[2, 2]``.
        H: Measurement matrix, shape ``[2, 4]``.

    Returns:
        ``(mean, cov)``: the updated state and covariance.
    """
    dtype = jnp.result_type(mean, cov, z, beta, R, H)
    mean, cov, z, beta, R, H = (jnp.asarray(a, dtype) for a in (mean, cov, z, beta, R, H))
    cov = symmetrize(cov)
    n = mean.shape[0]
    S = symmetrize(H @ cov @ H.T + R)
    K = psd_solve(S, H @ cov).T  # P H^T S^-1 (P, S symmetric)
    b0, bj = beta[0], beta[1:]
    use = bj > 0
    nu_j = jnp.where(use[:, None], z - (H @ mean)[None, :], 0.0)  # [M, 2]
    bj = jnp.where(use, bj, 0.0)
    nu = bj @ nu_j
    d = nu_j - nu[None, :]
    spread = (bj[:, None] * d).T @ d + b0 * jnp.outer(nu, nu)
    ikh = jnp.eye(n, dtype=dtype) - K @ H
    p_c = symmetrize(ikh @ cov @ ikh.T + K @ R @ K.T)
    new_mean = mean + K @ nu
    new_cov = b0 * cov + (1.0 - b0) * p_c + K @ symmetrize(spread) @ K.T
    return new_mean, symmetrize(new_cov)
