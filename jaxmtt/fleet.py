"""The fleet as arrays: parameters derived from a scenario, and the state at a decision.

Shared by the closed loop (`jaxmtt.sim`) and the planner (`jaxmtt.planning`), which both see the
fleet through these two pytrees.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.models.motion import ncv_matrices
from jaxmtt.sensors.camera import CameraParams
from jaxmtt.tracks.management import empty_table
from jaxmtt.types import AgentState, TrackTable
from jaxmtt.world.occlusion import OcclusionMap

if TYPE_CHECKING:
    from jaxtyping import Array, Float, Int

    from jaxmtt.config import Scenario


class FleetParams(NamedTuple):
    """Array-valued parameters of the fleet and the world, derived from a Scenario.

    Attributes:
        cams: Stacked camera parameters ``[n]``.
        v_max: Maximum speeds ``[n]``.
        v0: Base-policy speeds ``[n]``.
        d0: Base-policy radii ``[n]``.
        occ: Occlusion map.
        F: Target transition matrix over one sensing step.
        Q: Target process noise over one sensing step.
    """

    cams: CameraParams
    v_max: Float[Array, " n"]
    v0: Float[Array, " n"]
    d0: Float[Array, " n"]
    occ: OcclusionMap
    F: Float[Array, "4 4"]
    Q: Float[Array, "4 4"]


class FleetState(NamedTuple):
    """Everything the fleet knows and does at a decision instant.

    Attributes:
        agents: Agent states, stacked ``[n]``.
        tables: Post-consensus track tables, stacked ``[n]``.
        next_label: Per-agent label counters ``[n]``.
        control: Velocities commanded for the current epoch ``[n, 2]``.
    """

    agents: AgentState
    tables: TrackTable
    next_label: Int[Array, " n"]
    control: Float[Array, "n 2"]


#: A policy maps ``(key, fleet_state, params)`` to velocities ``[n, 2]``.
Policy = Callable[[jax.Array, FleetState, FleetParams], jax.Array]


def fleet_params(scenario: Scenario, dtype=jnp.float32) -> FleetParams:
    """Build the array parameters of a scenario (plain numpy maths, no tracing)."""
    agents = scenario.agents
    F, Q = ncv_matrices(scenario.sim.dt, scenario.target_sigma_a)
    occ = scenario.map.occlusion()
    return FleetParams(
        cams=CameraParams(
            fov=jnp.asarray([a.sensor.fov for a in agents], dtype),
            alpha=jnp.asarray([a.sensor.alpha for a in agents], dtype),
            r0=jnp.asarray([a.sensor.r0 for a in agents], dtype),
        ),
        v_max=jnp.asarray([a.v_max for a in agents], dtype),
        v0=jnp.asarray([a.v0 for a in agents], dtype),
        d0=jnp.asarray([a.base_radius for a in agents], dtype),
        occ=OcclusionMap(occ.rects.astype(dtype), occ.polys.astype(dtype)),
        F=jnp.asarray(F, dtype),
        Q=jnp.asarray(Q, dtype),
    )


def initial_state(scenario: Scenario, dtype=jnp.float32) -> FleetState:
    """All agents hovering at their starts with empty track tables."""
    n = len(scenario.agents)
    tr = scenario.tracker
    one = empty_table(tr.max_tracks, tr.window, dtype)
    tables = jax.tree.map(lambda a: jnp.broadcast_to(a, (n, *a.shape)), one)
    starts = jnp.asarray([a.start for a in scenario.agents], dtype)
    agents = AgentState(pos=starts, theta=jnp.zeros((n,), dtype), vel=jnp.zeros((n, 2), dtype))
    return FleetState(
        agents=agents,
        tables=tables,
        next_label=jnp.zeros((n,), jnp.int32),
        control=jnp.zeros((n, 2), dtype),
    )
