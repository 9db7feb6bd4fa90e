"""Decision functions of the fleet: ``decide(key, state, params) -> velocities[n, 2]``.

Each policy is built from a scenario by :func:`make_policy` and is a pure function, jitted by the
caller (the closed loop jits a whole trial around it).
"""

from __future__ import annotations

from functools import partial
from typing import TYPE_CHECKING

import jax

from jaxmtt.fleet import FleetParams, FleetState, Policy
from jaxmtt.planning.base_policy import base_policy

if TYPE_CHECKING:
    from jaxmtt.config import Scenario


def base_policy_decide(scenario: Scenario) -> Policy:
    """The paper's base policy for every agent, on its own post-consensus tracks."""
    period = scenario.sim.dt * scenario.sim.steps_per_epoch
    sign = scenario.planner.base_policy_sign

    def decide(key: jax.Array, state: FleetState, params: FleetParams) -> jax.Array:
        del key
        return jax.vmap(partial(base_policy, period=period, sign=sign))(
            state.agents.pos, state.tables, v0=params.v0, d0=params.d0
        )

    return decide


_POLICIES = {"base": base_policy_decide}

#: Names accepted by :func:`make_policy`.
POLICY_NAMES = tuple(_POLICIES)


def make_policy(name: str, scenario: Scenario) -> Policy:
    """The decision function called ``name`` for ``scenario``.

    Raises:
        ValueError: For an unknown name (the message lists the known ones).
    """
    if name not in _POLICIES:
        raise ValueError(f"policy = {name!r} is not known: choose from {list(POLICY_NAMES)}")
    return _POLICIES[name](scenario)
