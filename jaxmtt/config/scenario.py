"""The whole scenario: its cross-field checks, dictionary form and configuration hash."""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from jaxmtt.config.checks import AGENTS_MAX, ROLLOUTS_MAX, check_float, check_sequence, set_field
from jaxmtt.config.errors import ConfigError, FieldPath, as_path, show_value
from jaxmtt.config.map_truth import MapConfig, TruthConfig
from jaxmtt.config.sections import (
    COMMS_FAULT_DEFAULTS,
    SEARCH_HASH_NEUTRAL,
    AgentConfig,
    ConsensusConfig,
    PlannerConfig,
    SearchConfig,
    SimConfig,
    TrackerConfig,
)

__all__ = ["HASH_NEUTRAL_DEFAULTS", "Scenario"]

#: Fields added after results were published, per section, and their defaults: left out of
#: :meth:`Scenario.config_hash` at these values (older configurations keep their hash).
HASH_NEUTRAL_DEFAULTS = {
    "consensus": {**COMMS_FAULT_DEFAULTS, "max_neighbours": 0},
    "tracker": {"meas_overflow": "error"},
    "planner": {
        "local_agents": 0,
        "search_reward": "none",
        "search_cutoff": 40.0,
        "rollout_scan": "sim",
        "rollout_association": "lbp",
        "rollout_lbp_iterations": 5,
        "rollout_clutter_slots": 4,
        "optimizer": "de",
        "gradient_steps": 5,
        "gradient_starts": 2,
        "gradient_lr": 0.3,
        "soft_edge": 2.0,
        "soft_edge_final": 0.25,
        "soft_choice": 0.2,
    },
    "search": SEARCH_HASH_NEUTRAL,
}

_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*\Z")


def _poisson_margin(lam: float) -> int:
    """Clutter measurements to budget per scan: ``ceil(lam + 3 sqrt(lam))``."""
    return math.ceil(lam + 3.0 * math.sqrt(lam)) if lam > 0 else 0


@dataclass(frozen=True)
class Scenario:
    """A complete, validated experiment configuration.

    Cross-field checks (errors name top-level key paths such as ``agents[1].start``): agent
    starts, route points and replayed positions lie inside the map; ``tracker.max_meas`` holds
    every target's detection plus a clutter budget of ``ceil(lam + 3 sqrt(lam))`` with
    ``lam = sim.clutter_rate * fov^2`` for the widest camera; ``tracker.max_tracks`` is at
    least the number of targets; the agents of ``consensus.dropout`` exist.

    Attributes:
        name: Identifier (letters, digits, ``.``, ``_``, ``-``; starts with a letter or digit).
        map: The area and its occlusion.
        agents: The UAVs (non-empty).
        truth: Ground-truth generation.
        sim: Timing and simulated sensing.
        tracker: Every agent's tracker.
        consensus: Information consensus.
        planner: Rollout planner.
        target_sigma_a: Acceleration noise of the trackers' NCV motion model (m/s^2), in
            (0, 1e3].
        search: The undetected-target map (none by default).
    """

    name: str
    map: MapConfig
    agents: tuple[AgentConfig, ...]
    truth: TruthConfig
    sim: SimConfig
    tracker: TrackerConfig
    consensus: ConsensusConfig
    planner: PlannerConfig
    target_sigma_a: float = 1.0
    search: SearchConfig = SearchConfig()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME_RE.match(self.name):
            raise ConfigError(
                "",
                "name",
                f" = {show_value(self.name)} is not allowed: use letters, digits, '.', '_' and '-' "
                "(starting with a letter or digit)",
            )
        for key, cls in (
            ("map", MapConfig),
            ("truth", TruthConfig),
            ("sim", SimConfig),
            ("tracker", TrackerConfig),
            ("consensus", ConsensusConfig),
            ("planner", PlannerConfig),
            ("search", SearchConfig),
        ):
            if not isinstance(getattr(self, key), cls):
                raise ConfigError("", key, f" must be a {cls.__name__}, got {getattr(self, key)!r}")
        agents = check_sequence("", "agents", self.agents, "a list of AgentConfig")
        if not agents:
            raise ConfigError(
                "", "agents", " is empty: a scenario needs at least one agent ([[agents]] table)"
            )
        if len(agents) > AGENTS_MAX:
            raise ConfigError("", "agents", f" has {len(agents)} agents: allowed 1 to {AGENTS_MAX}")
        for i, a in enumerate(agents):
            if not isinstance(a, AgentConfig):
                raise ConfigError("", ("agents", i), f" must be an AgentConfig, got {a!r}")
        set_field(self, "agents", agents)
        set_field(
            self,
            "target_sigma_a",
            check_float("", "target_sigma_a", self.target_sigma_a, lo=0.0, lo_open=True, hi=1e3),
        )
        pl = self.planner
        joint = pl.all_at_once_population_per_dim * 2 * len(agents)
        if joint * pl.samples > ROLLOUTS_MAX:
            raise ConfigError(
                "",
                ("planner", "all_at_once_population_per_dim"),
                f" = {pl.all_at_once_population_per_dim} gives a joint population of {joint} "
                f"({len(agents)} agents, 2 dimensions each) times samples = {pl.samples} = "
                f"{joint * pl.samples} imagined rollouts per Q-value call: allowed at most "
                f"{ROLLOUTS_MAX}",
            )
        m = self.map
        where = (
            f"is outside the map: allowed x in [{m.x_range[0]!r}, {m.x_range[1]!r}] (map.x_range), "
            f"y in [{m.y_range[0]!r}, {m.y_range[1]!r}] (map.y_range)"
        )
        for i, a in enumerate(agents):
            if not m.contains(a.start):
                raise ConfigError("", ("agents", i, "start"), f" = {show_value(a.start)} {where}")
        if self.truth.kind == "route":
            for i, r in enumerate(self.truth.routes):
                names: list[FieldPath] = [
                    "start",
                    *(("waypoints", j) for j in range(len(r.waypoints))),
                    "end",
                ]
                for nm, pt in zip(names, r.points, strict=True):
                    if not m.contains(pt):
                        path = ("truth", "routes", i, *as_path(nm))
                        raise ConfigError("", path, f" = {show_value(pt)} {where}")
        elif self.truth.kind == "replay":
            rep = self.truth.replay_data()
            inside = (
                (rep.xy[:, 0] >= m.x_range[0])
                & (rep.xy[:, 0] <= m.x_range[1])
                & (rep.xy[:, 1] >= m.y_range[0])
                & (rep.xy[:, 1] <= m.y_range[1])
            )
            if not np.all(inside):
                k = int(np.argmin(inside))
                raise ConfigError(
                    "",
                    ("truth", "replay_file"),
                    f" = {show_value(self.truth.replay_file)}: data row {k + 1} (target "
                    f"{int(rep.target[k])}, t = {float(rep.t[k])!r}) at "
                    f"{show_value(rep.xy[k].tolist())} {where}",
                )
        n = self.truth.num_targets
        tr = self.tracker
        lam = self.sim.clutter_rate * max(a.sensor.fov for a in agents) ** 2
        need = n + _poisson_margin(lam)
        if tr.max_meas < need and tr.meas_overflow == "error":
            why = (
                f"the scenario has {n} targets and no clutter (sim.clutter_rate = 0)"
                if lam == 0
                else f"the scenario has {n} targets plus about {lam:.3g} clutter points per scan "
                f"(budget {need - n} = ceil(lam + 3 sqrt(lam)))"
            )
            raise ConfigError(
                "",
                ("tracker", "max_meas"),
                f" = {tr.max_meas} is too small: {why}; allowed >= {need} (or set "
                'tracker.meas_overflow = "drop" to pack each scan into fewer slots)',
            )
        for k, (agent, _, _) in enumerate(self.consensus.dropout):
            if agent >= len(agents):
                raise ConfigError(
                    "",
                    ("consensus", "dropout", k, 0),
                    f" = {agent} is not an agent: allowed 0 to {len(agents) - 1} (the scenario "
                    f"has {len(agents)} agents)",
                )
        if not self.search.enabled:
            for key, value, what in (
                ("search", pl.search, "map"),
                ("search_reward", pl.search_reward, "gospa"),
            ):
                if value == what:
                    raise ConfigError(
                        "",
                        ("planner", key),
                        f' = "{what}" needs the undetected-target map: set search.cells_x and '
                        "search.cells_y (allowed without the map: "
                        + ('"uncertain" or "none")' if key == "search" else '"none")'),
                    )
        if tr.max_tracks < n:
            raise ConfigError(
                "",
                ("tracker", "max_tracks"),
                f" = {tr.max_tracks} is too small: the scenario has {n} targets; allowed >= {n}",
            )

    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return len(self.agents)

    @property
    def num_targets(self) -> int:
        """Resolved number of targets (:attr:`TruthConfig.num_targets`)."""
        return self.truth.num_targets

    def to_dict(self, *, resolved: bool = True) -> dict[str, Any]:
        """The configuration as a JSON-ready dictionary, laid out like the TOML file.

        Args:
            resolved: Replace ``None`` defaults by the values they resolve to (``agents[].d0``
                = base radius, ``truth.n_targets``) and add ``truth.replay_sha256`` for replayed
                truth. ``False`` gives the raw fields (``None`` kept), which
                :func:`jaxmtt.config.scenario_from_dict` reads back to an equal
                Scenario.
        """
        return {
            "name": self.name,
            "target_sigma_a": self.target_sigma_a,
            "map": self.map.to_dict(resolved=resolved),
            "agents": [a.to_dict(resolved=resolved) for a in self.agents],
            "truth": self.truth.to_dict(resolved=resolved),
            "sim": self.sim.to_dict(),
            "tracker": self.tracker.to_dict(),
            "consensus": self.consensus.to_dict(),
            "planner": self.planner.to_dict(),
            "search": self.search.to_dict(),
        }

    def config_hash(self) -> str:
        """Stable SHA-256 hex digest of the canonical JSON of :meth:`to_dict` (resolved).

        Canonical: sorted keys, no whitespace, floats as Python's shortest round-trip repr.
        Configurations that resolve to the same values hash equally (``d0`` omitted or given as
        the FoV diagonal). A replay file enters by content (its SHA-256), not by path. The
        communication faults (``consensus.p_loss``, ``dropout``, ``max_tracks_per_message``)
        enter only when set, so a configuration without faults keeps the hash it had before
        they existed.
        """
        d = self.to_dict(resolved=True)
        if not self.search.enabled:  # no map: the hash of before [search] existed
            d.pop("search")
        for section, defaults in HASH_NEUTRAL_DEFAULTS.items():  # unchanged hashes at defaults
            if section not in d:
                continue
            for k, default in defaults.items():
                if getattr(getattr(self, section), k) == default:
                    d[section].pop(k)
        if self.truth.kind == "replay":
            d["truth"].pop("replay_file")
        text = json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()
