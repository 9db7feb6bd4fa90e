"""Search-and-track metrics of a finished trial: first detection, targets found, map calibration.

Post-processing of the arrays stored in a trial file, like :mod:`jaxmtt.metrics.tracking`;
``jaxmtt report`` and ``jaxmtt plot`` call :func:`trial_search_metrics` on every trial. The
definitions are written in ``docs/metrics.md`` ("Search and discovery"). Every one of them rests
on the *held* rule of :mod:`jaxmtt.metrics.held` (a CONFIRMED track within 10 m of the target),
applied at the end of every epoch (epoch ``e`` ends at sensing instant
``(e + 1) * steps_per_epoch``, time ``(e + 1) * period``):

* **held** ``[E, K]``: some agent holds target ``k``; **held by agent** ``[E, n, K]``: agent
  ``i``'s own confirmed tracks hold it (its picture after consensus);
* **found** ``[E, K]``: held at some epoch ``<= e`` (cumulative);
* **time to first detection** ``[K]``: the end time (s) of the first epoch at which the target is
  held; ``inf`` when it exists at some epoch end but is never held (never found), ``nan`` when it
  exists at no epoch end (nothing to find);
* **fractions** ``[E]``: of the targets that exist at the end of epoch ``e``, the fraction held
  and the fraction found (``nan`` when none exists);
* **map calibration**, only for trials whose file has the optional search-map arrays
  (:data:`MAP_ARRAYS`): the map's expected number of targets nobody has found, ``Σ λ``, against
  the true number. Per agent: ``search_mass[e, i]`` against the existing targets agent ``i`` does
  not hold; for the fleet: ``Σ search_map[e]`` (the cellwise minimum of the agents' maps) against
  the existing targets no agent holds.

Agents are UAV index ``i = 0 .. n-1`` in arrays (UAV ``i + 1`` for people).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from jaxmtt.metrics.held import HELD_RADIUS, targets_held

if TYPE_CHECKING:
    from jaxtyping import Bool, Float

#: Track status code of a confirmed track (``jaxmtt.types.CONFIRMED``, repeated to stay numpy).
_CONFIRMED = 2

#: The trial-file arrays :func:`trial_search_metrics` needs.
SEARCH_ARRAYS = ("truth_pos", "truth_exists", "tracks_mean", "tracks_status")

#: The optional arrays of a trial with an undetected-target search map: ``search_mass [E, n]``
#: (each agent's ``Σ_cells λ`` at the end of each epoch) and ``search_map [E, Gy, Gx]`` (the
#: cellwise minimum over agents of ``λ``; row = y cell, column = x cell).
MAP_ARRAYS = ("search_mass", "search_map")


class SearchMetrics(NamedTuple):
    """Search-and-track metrics of one trial (``E`` epochs, ``n`` agents, ``K`` targets).

    Attributes:
        time_s: End time of each epoch (s) ``[E]``.
        exists: Which targets exist at the end of each epoch ``[E, K]``.
        held_agent: Target held by agent ``i``'s own confirmed tracks ``[E, n, K]``.
        held: Target held by some agent ``[E, K]`` (``any`` of ``held_agent`` over agents).
        found: Target held at some epoch ``<= e`` ``[E, K]`` (whether it exists now or not).
        first_detection_s: End time (s) of the first epoch at which the target is held ``[K]``;
            ``inf``: it exists at some epoch end but is never held; ``nan``: it never exists
            at an epoch end.
        frac_held: Fraction of the existing targets that are held ``[E]`` (``nan``: none
            exists).
        frac_found: Fraction of the existing targets that have been found ``[E]`` (``nan``:
            none exists).
        unheld_agent: Existing targets that agent ``i`` does not hold ``[E, n]``.
        unheld_fleet: Existing targets that no agent holds ``[E]``.
        mass_agent: ``search_mass``, each agent's ``Σ λ`` ``[E, n]``; None without it.
        mass_fleet: ``Σ_cells search_map`` ``[E]``; None without it.
    """

    time_s: np.ndarray
    exists: np.ndarray
    held_agent: np.ndarray
    held: np.ndarray
    found: np.ndarray
    first_detection_s: np.ndarray
    frac_held: np.ndarray
    frac_found: np.ndarray
    unheld_agent: np.ndarray
    unheld_fleet: np.ndarray
    mass_agent: np.ndarray | None
    mass_fleet: np.ndarray | None


def held_by_agent(
    track_pos: Float[np.ndarray, "E n T 2"],
    track_ok: Bool[np.ndarray, "E n T"],
    target_pos: Float[np.ndarray, "E K 2"],
    target_exists: Bool[np.ndarray, "E K"],
    *,
    radius: float = HELD_RADIUS,
) -> Bool[np.ndarray, "E n K"]:
    """Which targets each agent holds with its own confirmed tracks.

    :func:`jaxmtt.metrics.held.targets_held` with each agent as a fleet of one.

    Args:
        track_pos: Track positions of every agent at each epoch end.
        track_ok: Which tracks count (normally ``status == CONFIRMED``).
        target_pos: Target positions at the same instants.
        target_exists: Which targets exist.
        radius: Distance (m) within which a track holds a target.

    Returns:
        ``held[E, n, K]``.
    """
    held = targets_held(
        np.asarray(track_pos)[:, :, None],
        np.asarray(track_ok, dtype=bool)[:, :, None],
        np.asarray(target_pos)[:, None],
        np.asarray(target_exists, dtype=bool)[:, None],
        radius=radius,
    )
    return np.asarray(held, dtype=bool)


def first_detection(
    held: Bool[np.ndarray, "E K"], exists: Bool[np.ndarray, "E K"], time_s: Float[np.ndarray, " E"]
) -> Float[np.ndarray, " K"]:
    """The time of the first epoch end at which each target is held.

    Args:
        held: Whether the fleet holds each target at each epoch end.
        exists: Whether each target exists then.
        time_s: The epoch end times (s).

    Returns:
        ``t[K]`` (s): ``inf`` for a target that exists at some epoch end but is never held,
        ``nan`` for one that exists at none.
    """
    held, exists = np.asarray(held, dtype=bool), np.asarray(exists, dtype=bool)
    first = np.argmax(held, axis=0)
    t = np.where(held.any(axis=0), np.asarray(time_s, dtype=float)[first], np.inf)
    return np.where(exists.any(axis=0), t, np.nan)


def _fraction(count: np.ndarray, total: np.ndarray) -> np.ndarray:
    total = np.asarray(total, dtype=float)
    return np.where(total > 0, count / np.where(total > 0, total, 1.0), np.nan)


def _map_array(arrays, name: str, shape: tuple[int | None, ...]) -> np.ndarray | None:
    if name not in arrays:
        return None
    a = np.asarray(arrays[name], dtype=float)
    if a.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, a.shape, strict=True)
    ):
        want = ", ".join("?" if s is None else str(s) for s in shape)
        raise ValueError(f"{name} has shape {list(a.shape)}, expected [{want}] (epochs first)")
    return a


def trial_search_metrics(
    arrays: dict[str, np.ndarray],
    steps_per_epoch: int,
    period: float,
    *,
    radius: float = HELD_RADIUS,
) -> SearchMetrics:
    """Time to first detection, targets found and held, and map calibration of one trial.

    Args:
        arrays: A trial file's arrays: at least :data:`SEARCH_ARRAYS`; the optional
            :data:`MAP_ARRAYS` add the calibration (either alone adds its half).
        steps_per_epoch: Sensing steps per epoch (``scenario.sim.steps_per_epoch``).
        period: Epoch length (s) (``scenario.sim.period``).
        radius: The held radius (m).

    Returns:
        The :class:`SearchMetrics`.

    Raises:
        ValueError: A map array whose shape does not fit the trial (``search_mass [E, n]``,
            ``search_map [E, Gy, Gx]``).
    """
    pos = np.asarray(arrays["tracks_mean"])[..., :2]  # [E, n, T, 2]
    ok = np.asarray(arrays["tracks_status"]) == _CONFIRMED
    E, n = ok.shape[:2]
    ends = steps_per_epoch * (np.arange(E) + 1)
    tp = np.asarray(arrays["truth_pos"])[ends]
    tx = np.asarray(arrays["truth_exists"])[ends].astype(bool)
    time_s = period * (np.arange(E) + 1.0)
    held_agent = held_by_agent(pos, ok, tp, tx, radius=radius)
    held = held_agent.any(axis=1)
    found = np.logical_or.accumulate(held, axis=0)
    n_exist = tx.sum(axis=1)
    mass_agent = _map_array(arrays, "search_mass", (E, n))
    smap = _map_array(arrays, "search_map", (E, None, None))
    return SearchMetrics(
        time_s=time_s,
        exists=tx,
        held_agent=held_agent,
        held=held,
        found=found,
        first_detection_s=first_detection(held, tx, time_s),
        frac_held=_fraction((held & tx).sum(axis=1), n_exist),
        frac_found=_fraction((found & tx).sum(axis=1), n_exist),
        unheld_agent=(tx[:, None, :] & ~held_agent).sum(axis=2),
        unheld_fleet=(tx & ~held).sum(axis=1),
        mass_agent=mass_agent,
        mass_fleet=None if smap is None else smap.sum(axis=(1, 2)),
    )
