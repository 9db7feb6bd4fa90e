"""Built-in scenarios.

* ``parking``: the paper's parking lot (Li, Krakow & Gopalswamy 2021, "Simulation Result"):
  140 x 100 m, four vegetation blocks, three heterogeneous UAVs, four walking targets.
* ``parking-authors``: the same lot with the values of the authors' published code: coarser
  cameras (alpha 0.3, 0.3, 0.24), measurement noise drawn from ``0.5 R`` while the filters
  assume ``R``, perfect simulated detection, a 40 m base-policy radius, confirmed tracks never
  deleted, plain JPDA, and their planner: minimise the summed position-covariance trace plus
  the MWTP terminal penalty, central fusion in the rollout, alpha cancelled there.
* ``forest``: the follow-up paper's random-forest lot (Li, Krakow & Gopalswamy, SMA-NBO, IROS
  2022; ``case: "poisson"`` of their code): parking's UAVs, cameras, routes and settings, no
  vegetation blocks, and per trial a fresh map of circular occluders of radius 5 m whose centres
  follow a non-overlapping Poisson process of density 0.003 per m^2 over the lot's canvas
  [-40, 100] x [-20, 80] (:mod:`jaxmtt.world.forest`).
* ``forest-r<R>-l<LAMBDA>``: the same with radius ``R`` in {1, 5} m and density ``LAMBDA`` in
  {0.001, 0.003, 0.005} per m^2, the six maps of their experiments (``forest-r5-l0.003`` equals
  ``forest`` but for its name).
* ``swarm``: the scale scenario (jaxmtt issue 16): 24 UAVs with parking's three cameras cycled,
  started on a 6 x 4 grid over a 400 x 300 m lot; 64 Levy-walk targets drawn per trial; a
  random forest (radius 5 m, 0.001 per m^2, about 120 circles) per trial; communication range
  100 m, so each UAV starts with 2-4 neighbours (an incomplete graph, hence Metropolis weights:
  doubly stochastic whatever the degrees, where the paper's are row-stochastic only), at most 6
  links per UAV (its nearest); 96 track slots; 16 measurement slots into which each scan packs
  its detections (``tracker.meas_overflow = "drop"``), LBP association; the planning
  belief is the 8 confirmed tracks nearest the planning UAV (``planner.belief_select = "near"``)
  and the fleet it imagines is itself and its 3 nearest UAVs (``planner.local_agents = 4``), on
  25 Monte Carlo samples (parking: 50).

Plain Python (no JAX): these are :class:`jaxmtt.config.Scenario` objects.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from jaxmtt.config.errors import ScenarioError
from jaxmtt.config.map_truth import (
    ForestConfig,
    MapConfig,
    RouteConfig,
    TruthConfig,
    forest_capacity,
)
from jaxmtt.config.scenario import Scenario
from jaxmtt.config.sections import (
    AgentConfig,
    ConsensusConfig,
    PlannerConfig,
    SensorConfig,
    SimConfig,
    TrackerConfig,
)

#: Vegetation of the paper's parking lot, ``(x_min, x_max, y_min, y_max)`` (m).
PARKING_RECTS = (
    (10.0, 65.0, 37.0, 42.0),
    (10.0, 65.0, 17.0, 23.0),
    (76.0, 93.0, 37.0, 42.0),
    (76.0, 100.0, 0.0, 23.0),
)

#: UAV starts (m), FoV sides (m) and sensing-quality factors of the paper.
PARKING_STARTS = ((25.0, 10.0), (20.0, 31.0), (10.0, 50.0))
PARKING_FOVS = (20.0, 25.0, 22.0)
PARKING_ALPHAS = (0.1, 0.15, 0.12)

#: Target routes of the parking lot (m): start, waypoints, end. The points are those of the
#: trajectories the authors' simulator walks (``data/env/ParkingTraj2.json`` of
#: TianqiLi7398/SMA_NBO, loaded by ``utils/simulator.py``, ``map_traj_doc``, for the default
#: trajectory type), read every 4 s (20 samples) and rounded to 0.1 m. Only target 1 crosses the
#: vegetation (the bottom strip near t = 9-12 s, the top strip near t = 21-24 s): the paper's
#: hand-offs. Targets 3 and 4 meet in the gap between the vegetation blocks near x = 65-76 m.
PARKING_ROUTES = (
    (
        (27.0, 1.0),
        (
            (28.3, 8.5),
            (29.8, 16.0),
            (31.4, 22.8),
            (32.9, 28.1),
            (34.9, 35.0),
            (37.2, 41.9),
            (39.9, 48.7),
            (44.6, 55.6),
            (48.5, 59.8),
        ),
        (50.7, 66.1),
    ),
    (
        (42.0, 7.2),
        (
            (34.6, 7.8),
            (27.8, 8.2),
            (21.3, 8.3),
            (14.4, 7.9),
            (7.8, 6.9),
            (0.4, 4.8),
            (-6.8, 1.7),
            (-12.8, -2.0),
            (-18.2, -6.1),
        ),
        (-23.9, -11.5),
    ),
    (
        (23.0, 32.0),
        (
            (30.7, 31.0),
            (39.1, 29.0),
            (45.1, 28.2),
            (52.3, 28.8),
            (59.4, 31.4),
            (65.2, 34.9),
            (70.2, 38.7),
            (75.9, 43.3),
            (83.3, 48.6),
        ),
        (90.8, 51.0),
    ),
    (
        (10.0, 55.7),
        (
            (16.1, 51.9),
            (22.5, 50.7),
            (29.5, 51.0),
            (36.4, 51.7),
            (44.0, 51.7),
            (50.9, 50.4),
            (57.6, 47.7),
            (64.7, 43.4),
            (70.9, 39.0),
        ),
        (76.0, 35.4),
    ),
)


def _parking() -> Scenario:
    agents = tuple(
        AgentConfig(start=s, sensor=SensorConfig(fov=f, alpha=a, r0=2.0), v_max=5.0, v0=5.0)
        for s, f, a in zip(PARKING_STARTS, PARKING_FOVS, PARKING_ALPHAS, strict=True)
    )
    return Scenario(
        name="parking",
        map=MapConfig(x_range=(-40.0, 100.0), y_range=(-20.0, 80.0), rects=PARKING_RECTS),
        agents=agents,
        truth=TruthConfig(
            kind="route",
            routes=tuple(RouteConfig(start=a, waypoints=w, end=b) for a, w, b in PARKING_ROUTES),
            speed_range=(1.0, 3.0),
        ),
        sim=SimConfig(dt=0.2, steps_per_epoch=5, epochs=40, p_d=0.9, noise_scale=1.0),
        tracker=TrackerConfig(p_d=0.9, confirm_m=2, confirm_n=3, delete_m=5, delete_n=5),
        consensus=ConsensusConfig(comm_range=200.0, iterations=5),
        planner=PlannerConfig(),
        target_sigma_a=1.0,
    )


def _parking_authors() -> Scenario:
    """``parking`` with the values of the authors' published code.

    ``docs/scenario.md`` cites each value by file and function of TianqiLi7398/SMA_NBO.
    """
    base = _parking()
    agents = tuple(
        dataclasses.replace(a, sensor=dataclasses.replace(a.sensor, alpha=alpha), d0=40.0)
        for a, alpha in zip(base.agents, (0.3, 0.3, 0.24), strict=True)
    )
    return dataclasses.replace(
        base,
        name="parking-authors",
        agents=agents,
        sim=dataclasses.replace(base.sim, noise_scale=0.5, p_d=1.0),
        tracker=dataclasses.replace(
            base.tracker,
            confirmed_deletion="never",
            max_pos_cov_trace=1e9,
            priority_gating=False,
        ),
        planner=dataclasses.replace(
            base.planner,
            reward="pos_cov_trace",
            terminal="mwtp",
            mwtp_gamma=0.5,
            rollout_alpha="cancel",
            rollout_fusion="central",
            search="none",
        ),
    )


#: Radii (m) and densities (per m^2) of the authors' forest maps (``poisson_map.py``, the
#: files of ``data/env/poisson/``), the grid of the ``forest-r<R>-l<LAMBDA>`` built-ins.
FOREST_RADII = (1.0, 5.0)
FOREST_DENSITIES = (0.001, 0.003, 0.005)

#: Circle slots per built-in forest density: the smallest multiple of 8 that a Poisson count
#: exceeds with probability <= 1e-6 over the lot (means 14, 42, 70; jaxmtt.config.forest_capacity),
#: but the default 96 for 0.003 (so that densities up to about 0.0037 share its program).
_FOREST_CAPACITY = {0.001: 40, 0.003: 96, 0.005: 120}


def _forest(radius: float = 5.0, density: float = 0.003, name: str = "forest") -> Scenario:
    """Parking's fleet, routes and settings on a random forest of circles (no vegetation)."""
    base = _parking()
    forest = ForestConfig(radius=radius, density=density, capacity=_FOREST_CAPACITY[density])
    return dataclasses.replace(
        base, name=name, map=dataclasses.replace(base.map, rects=(), forest=forest)
    )


def _forest_variant(radius: float, density: float) -> tuple[str, tuple[str, Callable]]:
    name = f"forest-r{radius:g}-l{density:g}"
    desc = f"forest with circles of radius {radius:g} m at density {density:g} per m^2"
    return name, (desc, lambda: _forest(radius, density, name))


#: The ``swarm`` lot (m): parking's lot scaled by about 2.9 in each direction, 24 UAVs on a
#: 6 x 4 grid, so each flies over about parking's area per UAV.
SWARM_X = (0.0, 400.0)
SWARM_Y = (0.0, 300.0)
SWARM_GRID = (6, 4)
SWARM_TARGETS = 64
#: Measurement slots per scan of the swarm (``tracker.meas_overflow = "drop"``): a 25 m view
#: holds 0.33 of the 64 targets on average, so 16 overflow only where targets crowd.
SWARM_MEAS = 16
#: Most links per UAV (``consensus.max_neighbours``): the grid gives 2 to 4 at the start.
SWARM_DEGREE = 6
#: The fleet a UAV imagines when it plans (``planner.local_agents``): itself and its 3 nearest.
SWARM_LOCAL = 4
#: Monte Carlo samples per Q-value of the swarm (parking: 50): with the local fleet, what keeps
#: an agent-by-agent decision of the 24 UAVs within 1 s on the 2-core CPU (docs/planning.md).
SWARM_SAMPLES = 25
#: Circles per m^2 of the swarm's forest (the lowest density of the follow-up's runs).
SWARM_DENSITY = 0.001


def _swarm() -> Scenario:
    """24 UAVs x 64 Levy targets on a 400 x 300 m forest, sparse communication (issue 16)."""
    base = _parking()
    cols, rows = SWARM_GRID
    (xa, xb), (ya, yb) = SWARM_X, SWARM_Y
    agents = []
    for i in range(cols * rows):
        r, c = divmod(i, cols)
        start = (xa + (c + 0.5) * (xb - xa) / cols, ya + (r + 0.5) * (yb - ya) / rows)
        k = i % len(PARKING_FOVS)
        sensor = SensorConfig(fov=PARKING_FOVS[k], alpha=PARKING_ALPHAS[k], r0=2.0)
        agents.append(AgentConfig(start=start, sensor=sensor, v_max=5.0, v0=5.0))
    area = (xb - xa) * (yb - ya)
    forest = ForestConfig(
        radius=5.0, density=SWARM_DENSITY, capacity=forest_capacity(SWARM_DENSITY * area)
    )
    return dataclasses.replace(
        base,
        name="swarm",
        map=MapConfig(x_range=SWARM_X, y_range=SWARM_Y, rects=(), forest=forest),
        agents=tuple(agents),
        truth=TruthConfig(
            kind="levy", n_targets=SWARM_TARGETS, speed_range=(1.0, 3.0), per_trial=True
        ),
        tracker=dataclasses.replace(
            base.tracker,
            max_tracks=96,
            max_meas=SWARM_MEAS,
            meas_overflow="drop",
            association="lbp",
        ),
        consensus=dataclasses.replace(
            base.consensus, comm_range=100.0, weights="metropolis", max_neighbours=SWARM_DEGREE
        ),
        planner=dataclasses.replace(
            base.planner,
            belief_tracks=8,
            belief_select="near",
            local_agents=SWARM_LOCAL,
            samples=SWARM_SAMPLES,
        ),
    )


_BUILTINS: dict[str, tuple[str, Callable[[], Scenario]]] = {
    "parking": (
        "the paper's parking lot: 3 UAVs, 4 route targets, 4 vegetation blocks, 40 epochs",
        _parking,
    ),
    "parking-authors": (
        "parking with the authors' code values: alpha 0.3/0.3/0.24, sim noise 0.5 R, "
        "sim p_d 1, d0 40 m, no deletion of confirmed tracks, covariance-trace reward + MWTP",
        _parking_authors,
    ),
    "forest": (
        "parking's fleet and routes on a random forest per trial: circles of radius 5 m, "
        "non-overlapping Poisson centres at 0.003 per m^2 (the SMA-NBO follow-up)",
        _forest,
    ),
    **dict(_forest_variant(r, lam) for r in FOREST_RADII for lam in FOREST_DENSITIES),
    "swarm": (
        "24 UAVs (parking's 3 cameras) x 64 Levy targets on a 400 x 300 m random forest, "
        "communication range 100 m (an incomplete graph), LBP association, local planning belief",
        _swarm,
    ),
}


def list_builtins() -> tuple[str, ...]:
    """Names of the built-in scenarios."""
    return tuple(_BUILTINS)


def builtin_description(name: str) -> str:
    """One-line description of a built-in scenario."""
    return _BUILTINS[_check_name(name)][0]


def _check_name(name: str) -> str:
    if name not in _BUILTINS:
        raise ScenarioError(
            f"unknown built-in scenario {name!r}; built-ins: {', '.join(_BUILTINS)}"
        )
    return name


def builtin(name: str) -> Scenario:
    """A built-in scenario by name.

    Raises:
        ScenarioError: If there is no built-in of that name (the message lists them).
    """
    return _BUILTINS[_check_name(name)][1]()
