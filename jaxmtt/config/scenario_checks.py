"""Scenario settings that are valid but probably not what the author meant (warnings).

:func:`suspicious_settings` returns one message per rule that applies; the loader issues them as
:class:`~jaxmtt.config.ScenarioWarning` (``warning: ...`` lines on the command line, errors
under ``jaxmtt scenario check --strict``). Numpy only: ``jaxmtt scenario`` imports no JAX.

* ``truth.truth_seed`` written with ``truth.per_trial = true``: each trial then draws its truth
  from the experiment seed and its index, and ``truth_seed`` is not read;
* ``planner.belief_tracks`` below the number of targets: the planner plans for at most that
  many tracks (it drops the most certain ones), so some targets are never planned for;
* no UAV can reach any target: for every UAV and target, the target's possible positions (its
  route for ``kind = "route"``, the map for ``"levy"``, the recorded positions for
  ``"replay"``) stay farther from the UAV's start than ``v_max * duration + fov / sqrt(2)``
  (the farthest its camera's square can reach within the trial);
* a dense forest, written in the file's ``[map.forest]``: ``density * pi * radius^2`` (the
  fraction of the canvas the circles would cover) above :data:`DENSE_FOREST`: the one-by-one
  placement then leaves some drawn circles out (random sequential packing of discs jams near a
  covered fraction of 0.55), so maps hold fewer circles than ``density`` says.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from jaxmtt.config.scenario import Scenario


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Distance from point ``p`` to the segment ``a``-``b``."""
    ab = b - a
    t = 0.0 if not np.any(ab) else float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def _rect_distance(p: np.ndarray, x_range, y_range) -> float:
    dx = max(x_range[0] - p[0], 0.0, p[0] - x_range[1])
    dy = max(y_range[0] - p[1], 0.0, p[1] - y_range[1])
    return math.hypot(dx, dy)


def target_distances(scenario: Scenario) -> np.ndarray | None:
    """``[n_agents, K]``: how close each target can come to each UAV's start (m), or None.

    None when the targets' positions are not known without drawing them (a replay file that
    cannot be read here).
    """
    truth = scenario.truth
    starts = [np.asarray(a.start, float) for a in scenario.agents]
    if truth.kind == "route":
        routes = [np.asarray([r.start, *r.waypoints, r.end], float) for r in truth.routes]
        return np.array(
            [
                [
                    min(_segment_distance(p, pts[j], pts[j + 1]) for j in range(len(pts) - 1))
                    for pts in routes
                ]
                for p in starts
            ]
        )
    if truth.kind == "levy":
        m = scenario.map
        d = [_rect_distance(p, m.x_range, m.y_range) for p in starts]
        return np.repeat(np.asarray(d)[:, None], truth.num_targets, axis=1)
    try:
        data = truth.replay_data()
    except Exception:  # noqa: BLE001 - a replay file that cannot be read: no opinion
        return None
    xy = np.asarray(data.xy, float)
    ids = np.asarray(data.target)
    out = np.zeros((len(starts), truth.num_targets))
    for j, k in enumerate(np.unique(ids)):
        pts = xy[ids == k]
        out[:, j] = [float(np.min(np.linalg.norm(pts - p, axis=-1))) for p in starts]
    return out


#: Covered fraction ``density * pi * radius^2`` of a forest above which the loader warns.
#: Measured on 2000 maps (``docs/scenario.md``, "Circles and the forest"): at 0.39 (radius 5 m,
#: density 0.005, 256 proposals) 1.6 % of the maps leave a circle out; at 0.24 (density 0.003)
#: none does.
DENSE_FOREST = 0.35


#: Share of the imagined false alarms' Poisson mass that ``planner.rollout_clutter_slots`` may
#: cut off before the loader warns.
CLUTTER_CUT = 0.01


def _poisson_tail(lam: float, k: int) -> float:
    """``P(N > k)`` for ``N ~ Poisson(lam)``."""
    term = cdf = math.exp(-lam)
    for c in range(1, k + 1):
        term *= lam / c
        cdf += term
    return max(0.0, 1.0 - cdf)


def _imagined_clutter(scenario: Scenario) -> list[str]:
    """The tracker fidelity's false-alarm slots against the imagined rate of the widest view."""
    pl = scenario.planner
    rate = (
        scenario.sim.clutter_rate if pl.rollout_scan == "sim" else scenario.tracker.clutter_density
    )
    src = "sim.clutter_rate" if pl.rollout_scan == "sim" else "tracker.clutter_density"
    if rate <= 0:
        return []
    fov = max(a.sensor.fov for a in scenario.agents)
    lam = rate * fov * fov
    k = pl.rollout_clutter_slots
    cut = _poisson_tail(lam, k)
    if cut <= CLUTTER_CUT:
        return []
    need = k
    while _poisson_tail(lam, need) > CLUTTER_CUT and need < 64:
        need += 1
    return [
        f"planner.rollout_clutter_slots = {k} holds the imagined false alarms of a scan only "
        f"{100 * (1 - cut):.0f} % of the time ({src} = {rate:g} gives {lam:.3g} per scan of "
        f"the {fov:g} m view); the tracker fidelity then imagines less clutter than it assumes; "
        f"set rollout_clutter_slots >= {need} (cuts at most {100 * CLUTTER_CUT:g} %)"
    ]


def suspicious_settings(scenario: Scenario, written: Mapping[str, Any]) -> list[str]:
    """Messages for settings that are valid but probably unintended (module doc)."""
    out = []
    forest = scenario.map.forest
    if forest is not None and (written.get("map") or {}).get("forest"):
        covered = forest.density * math.pi * forest.radius**2
        if covered > DENSE_FOREST:
            out.append(
                f"map.forest: density * pi * radius^2 = {covered:.3g} of the canvas would be "
                f"covered (above {DENSE_FOREST:g}): the one-by-one placement ({forest.attempts} "
                "proposals per circle) will leave some drawn circles out (random sequential "
                "packing of discs jams near 0.55), so maps hold fewer circles than density "
                "says; lower density or radius, or raise attempts"
            )
    truth = written.get("truth") or {}
    if scenario.truth.per_trial and truth.get("truth_seed", 0) != 0:
        out.append(
            f"truth.truth_seed = {truth['truth_seed']} is not used with truth.per_trial = true "
            "(each trial draws its own truth from the experiment seed and its index); remove "
            "it, or set per_trial = false to share one truth drawn from truth_seed"
        )
    pl = scenario.planner
    if pl.search == "map" and pl.coverage != "hover":
        out.append(
            f'planner.coverage = "{pl.coverage}" is ignored with planner.search = "map" (an '
            "agent with nothing near flies toward the map's mass); remove it, or choose another "
            "planner.search"
        )
    sc = scenario.search
    if sc.enabled and pl.search != "map" and pl.search_reward == "none":
        out.append(
            "search: the undetected-target map is kept but nothing reads it (planner.search is "
            f'"{pl.search}" and planner.search_reward "none"); set planner.search = "map" or '
            'search_reward = "gospa", or remove [search]'
        )
    if pl.fidelity == "tracker":
        out.extend(_imagined_clutter(scenario))
    k, b = scenario.num_targets, scenario.planner.belief_tracks
    if b < k and scenario.planner.belief_select != "near":  # "near": a local belief, by design
        out.append(
            f"planner.belief_tracks = {b} is smaller than the {k} targets: the planner plans for "
            f"at most {b} tracks (it drops the most certain ones), so some targets are never "
            f"planned for; set belief_tracks >= {k} (at most tracker.max_tracks = "
            f"{scenario.tracker.max_tracks})"
        )
    dist = target_distances(scenario)
    if dist is not None and dist.size:
        duration = scenario.sim.epochs * scenario.sim.period
        reach = np.array(
            [a.v_max * duration + a.sensor.fov / math.sqrt(2.0) for a in scenario.agents]
        )
        if not np.any(dist <= reach[:, None]):
            i = int(np.argmin(np.min(dist - reach[:, None], axis=1)))
            out.append(
                f"no UAV can reach any target within the trial's {duration:g} s: the nearest "
                f"target stays {float(np.min(dist[i])):.1f} m from UAV {i + 1}'s start "
                f"(agents[{i}].start), which its camera reaches only within "
                f"{reach[i]:.1f} m (v_max * duration + fov / sqrt(2)); move the starts, the "
                "targets or the map, or raise v_max or sim.epochs"
            )
    return out
