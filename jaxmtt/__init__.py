"""jaxmtt: multi-agent sensor planning for multi-target tracking in JAX.

The public API, imported lazily so that ``import jaxmtt`` (and the ``jaxmtt scenario`` command)
does not pay for importing JAX until a JAX-backed name is used::

    import jaxmtt
    sc = jaxmtt.load_scenario("parking")
    decide = jaxmtt.make_policy("agent-by-agent", sc)
    res = jax.jit(lambda k: jaxmtt.simulate(k, sc, decide))(jaxmtt.trial_key(0, 0))
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    # configuration and scenarios
    "Scenario": "jaxmtt.config",
    "AgentConfig": "jaxmtt.config",
    "SensorConfig": "jaxmtt.config",
    "MapConfig": "jaxmtt.config",
    "TruthConfig": "jaxmtt.config",
    "SimConfig": "jaxmtt.config",
    "TrackerConfig": "jaxmtt.config",
    "ConsensusConfig": "jaxmtt.config",
    "PlannerConfig": "jaxmtt.config",
    "ConfigError": "jaxmtt.config",
    "ScenarioError": "jaxmtt.config",
    "load_scenario": "jaxmtt.config",
    "scenario_from_dict": "jaxmtt.config",
    "builtin": "jaxmtt.config",
    # experiments
    "run_experiment": "jaxmtt.experiments.run",
    "load_results": "jaxmtt.experiments.results",
    # closed loop and policies
    "simulate": "jaxmtt.sim.closed_loop",
    "trial_key": "jaxmtt.sim.closed_loop",
    "TrialResult": "jaxmtt.sim.closed_loop",
    "make_policy": "jaxmtt.planning.policies",
    "register_policy": "jaxmtt.planning.policies",
    "plan_inputs": "jaxmtt.planning.policies",
    "state_at": "jaxmtt.sim.replay",
    "decision_key": "jaxmtt.sim.replay",
    "pad_scans": "jaxmtt.sim.replay",
    "track_scans": "jaxmtt.sim.replay",
    "POLICY_NAMES": "jaxmtt.planning.policies",
    "FleetState": "jaxmtt.fleet",
    "FleetParams": "jaxmtt.fleet",
    "fleet_params": "jaxmtt.fleet",
    # planning
    "q_values": "jaxmtt.planning.qvalue",
    "plan_values": "jaxmtt.planning.nbo",
    "nominal_trajectory": "jaxmtt.planning.nbo",
    "PlanInputs": "jaxmtt.planning.qvalue",
    "Belief": "jaxmtt.planning.belief",
    # tracking kernels
    "tracker_step": "jaxmtt.tracks.tracker",
    "consensus": "jaxmtt.consensus",
    "ospa": "jaxmtt.metrics.ospa",
    "gospa": "jaxmtt.metrics.ospa",
    "gospa_parts": "jaxmtt.metrics.tracking",
    "trial_metrics": "jaxmtt.metrics.tracking",
    "TrackTable": "jaxmtt.types",
}

__all__ = [*_EXPORTS, "__version__"]


def _package_version() -> str:
    """The installed distribution's version (``pyproject.toml`` is its one source)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("jaxmtt")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        return _package_version()
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'jaxmtt' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
