"""Built-in scenarios.

* ``parking``: the paper's parking lot (Li, Krakow & Gopalswamy 2021, "Simulation Result"):
  140 x 100 m, four vegetation blocks, three heterogeneous UAVs, four walking targets.
* ``parking-authors``: the same lot with the values of the authors' published code: coarser
  cameras (alpha 0.3, 0.3, 0.24), measurement noise drawn from ``0.5 R`` while the filters
  assume ``R``, perfect simulated detection and a 40 m base-policy radius.

Plain Python (no JAX): these are :class:`jaxmtt.config.Scenario` objects.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from jaxmtt.config import (
    AgentConfig,
    ConsensusConfig,
    MapConfig,
    PlannerConfig,
    RouteConfig,
    Scenario,
    ScenarioError,
    SensorConfig,
    SimConfig,
    TrackerConfig,
    TruthConfig,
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

#: Target routes ``(start, end)`` of the parking lot (m).
PARKING_ROUTES = (
    ((27.0, 1.0), (51.0, 66.0)),
    ((42.0, 7.0), (-24.0, -11.0)),
    ((23.0, 32.0), (91.0, 51.0)),
    ((10.0, 56.0), (76.0, 35.0)),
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
            routes=tuple(RouteConfig(start=a, end=b) for a, b in PARKING_ROUTES),
            speed_range=(1.0, 3.0),
        ),
        sim=SimConfig(dt=0.2, steps_per_epoch=5, epochs=40, p_d=0.9, noise_scale=1.0),
        tracker=TrackerConfig(p_d=0.9, confirm_m=2, confirm_n=3, delete_m=5, delete_n=5),
        consensus=ConsensusConfig(comm_range=200.0, iterations=5),
        planner=PlannerConfig(),
        target_sigma_a=1.0,
    )


def _parking_authors() -> Scenario:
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
    )


_BUILTINS: dict[str, tuple[str, Callable[[], Scenario]]] = {
    "parking": (
        "the paper's parking lot: 3 UAVs, 4 route targets, 4 vegetation blocks, 40 epochs",
        _parking,
    ),
    "parking-authors": (
        "parking with the authors' code values: alpha 0.3/0.3/0.24, sim noise 0.5 R, "
        "sim p_d 1, d0 40 m",
        _parking_authors,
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
