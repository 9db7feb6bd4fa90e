"""The flat configuration sections: camera, agent, tracker, simulation, consensus, planner.

Each is a :func:`jaxmtt.config.fields.section`: one :func:`~jaxmtt.config.fields.setting` line
per field declares its default, range or choices and doc; the checks, ``to_dict`` and the
docstrings' ``Attributes:`` are generated from them. Cross-field rules are each section's
``_check``.
"""

from __future__ import annotations

import math
from typing import Any

from jaxmtt.config.checks import (
    AGENTS_MAX,
    DT_MAX,
    LENGTH_MAX,
    PERIOD_MAX,
    ROLLOUTS_MAX,
    SPEED_MAX,
    STEPS_MAX,
    check_covariance,
    check_float,
    check_number,
    check_point,
    check_sequence,
    set_field,
)
from jaxmtt.config.choices import (
    ASSOCIATIONS,
    BASE_POLICY_SIGNS,
    BELIEF_SELECT,
    CONFIRMED_DELETION,
    CONSENSUS_WEIGHTS,
    COVERAGE,
    DE_STRATEGIES,
    EXACT_JPDA_MAX,
    FIDELITIES,
    LBP_MEAS_MAX,
    MEAS_OVERFLOW,
    OPTIMIZERS,
    REWARD_EVERY,
    REWARDS,
    ROLLOUT_ALPHA,
    ROLLOUT_FUSION,
    ROLLOUT_SCAN,
    SEARCH,
    SEARCH_BIRTHS,
    SEARCH_FUSION,
    SEARCH_LOST,
    SEARCH_REWARDS,
    TERMINALS,
)
from jaxmtt.config.errors import ConfigError, show_value
from jaxmtt.config.fields import section, setting

__all__ = [
    "COMMS_FAULT_DEFAULTS",
    "DROPOUTS_MAX",
    "TIME_MAX",
    "AgentConfig",
    "ConsensusConfig",
    "PlannerConfig",
    "SEARCH_HASH_NEUTRAL",
    "SearchConfig",
    "SensorConfig",
    "SimConfig",
    "TrackerConfig",
]

_POSITIVE = {"lo": 0.0, "lo_open": True}


@section("sensor")
class SensorConfig:
    """A camera: square field of view and the paper's range-bearing noise."""

    fov: float = setting(
        20.0, doc="Side of the square field of view (m).", hi=LENGTH_MAX, **_POSITIVE
    )
    alpha: float = setting(0.1, doc="Sensing-quality factor in ``R``.", hi=1e6, **_POSITIVE)
    r0: float = setting(
        2.0, doc="Minimal effective range in ``R`` (m).", hi=LENGTH_MAX, **_POSITIVE
    )


@section("tracker")
class TrackerConfig:
    """Settings of every agent's tracker (JPDA + M-of-N track management)."""

    p_d: float = setting(
        0.9, doc="Detection probability assumed by the tracker.", lo=0.0, lo_open=True, hi=1.0
    )
    p_g: float = setting(
        0.999,
        doc="Gate probability (chi-square gate on the innovation).",
        lo=0.0,
        hi=1.0,
        lo_open=True,
        hi_open=True,
    )
    clutter_density: float = setting(
        1e-4,
        doc="False-alarm (and new-target) density assumed by JPDA, per m^2. The simulation can "
        'have no clutter at all; JPDA still needs a density for the hypothesis "this '
        'measurement is not from this track".',
        lo=1e-12,
        hi=1e3,
    )
    association: str = setting(
        "exact",
        doc='``"exact"`` (dynamic programming over measurement subsets) or ``"lbp"`` (loopy '
        "belief propagation).",
        choices=ASSOCIATIONS,
    )
    lbp_iterations: int = setting(
        20, doc="Iterations of loopy belief propagation.", lo=1, hi=10_000
    )
    confirm_m: int = setting(
        2,
        doc="Confirmation needs ``confirm_m`` detections ...",
        lo=1,
        hi=64,
        allows="integer in [1, confirm_n]",
    )
    confirm_n: int = setting(3, doc="... in the last ``confirm_n`` counted scans.", lo=1, hi=64)
    delete_m: int = setting(
        5,
        doc="Deletion after ``delete_m`` misses ...",
        lo=1,
        hi=64,
        allows="integer in [1, delete_n]",
    )
    delete_n: int = setting(5, doc="... in the last ``delete_n`` counted scans.", lo=1, hi=64)
    max_pos_cov_trace: float = setting(
        2000.0,
        doc="Delete a track whose position-covariance trace exceeds this (m^2). It is what ends "
        "a *coasting* track (a confirmed track that no measurement updates any more); a very "
        "large value (``1e9``) disables it in practice.",
        hi=1e12,
        **_POSITIVE,
    )
    count_sigma: float = setting(
        1.0,
        doc="The counting rule's margin: a scan counts for a track when its predicted position "
        "widened by ``count_sigma`` standard deviations per axis lies inside the FoV (and "
        "outside occlusion), or when the track was detected (0 = the predicted position alone).",
        lo=0.0,
        hi=100.0,
    )
    coast_trace: float = setting(
        25.0,
        doc="A track whose predicted position-covariance trace exceeds this (m^2) is *coasting* "
        "(no measurement has updated it for a while).",
        hi=1e12,
        **_POSITIVE,
    )
    priority_gating: bool = setting(
        True,
        doc="With ``true`` a coasting track, or one the camera is not expected to see (hidden "
        "or out of view), may only take measurements that no other track gates: no coalescence "
        "onto well-tracked neighbours (``docs/tracks.md``); ``false`` is plain JPDA.",
    )
    confirmed_deletion: str = setting(
        "misses",
        doc='``"misses"`` (the paper\'s M-of-N deletion of confirmed tracks) or ``"never"`` (the '
        "authors' code: a confirmed track is only ended by ``max_pos_cov_trace``).",
        choices=CONFIRMED_DELETION,
    )
    birth_vel_std: float = setting(
        3.0,
        doc="Standard deviation of the unknown velocity of a new track (m/s).",
        hi=SPEED_MAX,
        **_POSITIVE,
    )
    birth_cov: tuple[tuple[float, ...], ...] | None = setting(
        None,
        kind="custom",
        doc="Optional explicit 4x4 initial covariance of a new track (overrides the default "
        "``blockdiag(R(z), birth_vel_std^2 I)``).",
        allows="(none), or a symmetric positive-definite 4x4 matrix, entries in [-1e12, 1e12]",
    )
    hit_threshold: float = setting(
        0.5,
        doc="A track counts a scan as a detection when ``1 - beta_0 >=`` this.",
        lo=0.0,
        lo_open=True,
        hi=1.0,
    )
    max_tracks: int = setting(8, doc="Track slots per agent (static capacity ``T``).", lo=1, hi=256)
    max_meas: int = setting(
        6,
        kind="custom",
        doc="Measurement slots per scan (static capacity ``M``).",
        allows=f'integer in [1, {EXACT_JPDA_MAX}] with association = "exact", [1, '
        f'{LBP_MEAS_MAX}] with "lbp"',
    )
    meas_overflow: str = setting(
        "error",
        doc='``"error"`` (default): ``max_meas`` must hold every target plus a clutter margin '
        '(checked when the scenario is loaded), so a scan never drops a detection; ``"drop"``: '
        "``max_meas`` may be smaller; each scan packs its detections into the slots and, when "
        "there are more, keeps a uniformly random ``max_meas`` of them. Simulated scans only: a "
        "replayed scan must still fit its slots. For large maps of small cameras (``swarm``: 64 "
        "targets, a few in any one view), where slots for every target would make each scan's "
        "JPDA 64 measurements wide.",
        choices=MEAS_OVERFLOW,
    )

    def _check(self) -> None:
        o = "tracker"
        for m, n in (("confirm_m", "confirm_n"), ("delete_m", "delete_n")):
            if getattr(self, m) > getattr(self, n):
                raise ConfigError(
                    o,
                    m,
                    f" = {getattr(self, m)} exceeds {n} = {getattr(self, n)}: allowed "
                    f"[1, {n}] ({m} of the last {n} scans)",
                )
        if self.birth_cov is not None:
            set_field(
                self, "birth_cov", check_covariance(o, "birth_cov", self.birth_cov, 4, limit=1e12)
            )
        hi_meas = EXACT_JPDA_MAX if self.association == "exact" else LBP_MEAS_MAX
        check_number(o, "max_meas", self.max_meas, lo=1, hi=hi_meas, integer=True)

    @property
    def window(self) -> int:
        """Length of the detection-history window, ``max(confirm_n, delete_n)``."""
        return max(self.confirm_n, self.delete_n)


@section("agent")
class AgentConfig:
    """One UAV: start position, camera, speed limit and base-policy parameters."""

    start: tuple[float, float] = setting(
        kind="custom", doc="Initial position ``(x, y)`` (m).", allows="a point inside the map"
    )
    sensor: SensorConfig = setting(
        kind="custom",
        doc="The agent's camera (a :class:`SensorConfig`; in TOML the flat keys ``fov``, "
        "``alpha``, ``r0``).",
        allows="a SensorConfig",
        default_factory=SensorConfig,
    )
    v_max: float = setting(5.0, doc="Maximal speed (m/s).", hi=SPEED_MAX, **_POSITIVE)
    v0: float = setting(
        5.0,
        doc="Speed of the base policy (m/s).",
        hi=SPEED_MAX,
        allows="in (0, v_max]",
        **_POSITIVE,
    )
    d0: float | None = setting(
        None,
        kind="float",
        optional=True,
        doc="Base-policy radius (m): the base policy considers the tracks within ``d0``. "
        "``None`` means the diagonal of the field of view, ``sensor.fov * sqrt(2)`` (the "
        "paper's choice); see :attr:`base_radius`.",
        hi=10 * LENGTH_MAX,
        **_POSITIVE,
    )

    def _check(self) -> None:
        o = "agent"
        set_field(self, "start", check_point(o, "start", self.start))
        if not isinstance(self.sensor, SensorConfig):
            raise ConfigError(o, "sensor", f" must be a SensorConfig, got {self.sensor!r}")
        if self.v0 > self.v_max:
            raise ConfigError(
                o, "v0", f" = {self.v0!r} exceeds v_max = {self.v_max!r}: allowed (0, v_max]"
            )

    @property
    def base_radius(self) -> float:
        """The resolved base-policy radius: ``d0``, or the FoV diagonal when ``d0`` is None."""
        return self.sensor.fov * math.sqrt(2.0) if self.d0 is None else self.d0

    def to_dict(self, *, resolved: bool = False) -> dict[str, Any]:
        """Flat dictionary as in a ``[[agents]]`` table (``d0`` resolved when ``resolved``)."""
        return {
            "start": list(self.start),
            "fov": self.sensor.fov,
            "alpha": self.sensor.alpha,
            "r0": self.sensor.r0,
            "v_max": self.v_max,
            "v0": self.v0,
            "d0": self.base_radius if resolved else self.d0,
        }


@section("sim")
class SimConfig:
    """The simulated world's timing and sensing."""

    dt: float = setting(
        0.2,
        doc="Sensing step (s) (0.2 s = the paper's 5 Hz); the control period "
        "``dt * steps_per_epoch`` is at most a day.",
        hi=DT_MAX,
        **_POSITIVE,
    )
    steps_per_epoch: int = setting(
        5, doc="Sensing steps per control epoch (5: control at 1 Hz).", lo=1, hi=10_000
    )
    epochs: int = setting(
        40,
        doc="Control epochs per trial, with ``epochs * steps_per_epoch`` at most 10^7 sensing "
        "steps.",
        lo=1,
        hi=1_000_000,
    )
    p_d: float = setting(0.9, doc="Simulated detection probability.", lo=0.0, lo_open=True, hi=1.0)
    noise_scale: float = setting(
        1.0,
        doc="The simulated measurement noise covariance is ``noise_scale * R``.",
        hi=1e6,
        **_POSITIVE,
    )
    clutter_rate: float = setting(
        0.0, doc="False alarms per m^2 of field of view per scan.", lo=0.0, hi=1e3
    )

    def _check(self) -> None:
        o = "sim"
        if self.epochs * self.steps_per_epoch > STEPS_MAX:
            raise ConfigError(
                o,
                "epochs",
                f" = {self.epochs} times steps_per_epoch = {self.steps_per_epoch} is "
                f"{self.epochs * self.steps_per_epoch} sensing steps per trial: allowed at most "
                f"{STEPS_MAX} (epochs <= {STEPS_MAX // self.steps_per_epoch} with this "
                "steps_per_epoch)",
            )
        if self.dt * self.steps_per_epoch > PERIOD_MAX:
            raise ConfigError(
                o,
                "dt",
                f" = {self.dt!r} times steps_per_epoch = {self.steps_per_epoch} is a control "
                f"period of {self.dt * self.steps_per_epoch!r} s: allowed at most {PERIOD_MAX!r} s "
                "(one day)",
            )

    @property
    def period(self) -> float:
        """Control period ``dt * steps_per_epoch`` (s)."""
        return self.dt * self.steps_per_epoch

    @property
    def n_steps(self) -> int:
        """Sensing steps per trial, ``epochs * steps_per_epoch``."""
        return self.epochs * self.steps_per_epoch


#: Longest time of a dropout interval (s): the longest trial, ``STEPS_MAX * DT_MAX``.
TIME_MAX = STEPS_MAX * DT_MAX
#: Most rows of ``consensus.dropout``.
DROPOUTS_MAX = 10_000
#: The communication-fault fields of :class:`ConsensusConfig` and their defaults (no faults):
#: left out of :meth:`Scenario.config_hash` at these values, so that configurations written
#: before the faults existed keep their hash.
COMMS_FAULT_DEFAULTS = {"p_loss": 0.0, "dropout": (), "max_tracks_per_message": 0}


@section("consensus")
class ConsensusConfig:
    """Consensus (KLA information averaging) between agents in communication range.

    ``p_loss``, ``dropout`` and ``max_tracks_per_message`` are communication faults of the
    closed loop (``docs/consensus.md``, "Communication faults"); their defaults give the
    fault-free network of the paper. The planner's imagined consensus ignores them
    (``docs/planning.md``).
    """

    comm_range: float = setting(
        200.0,
        doc="Communication range d_c (m) (beyond the map's diagonal: always in range).",
        lo=0.0,
        hi=1e9,
    )
    iterations: int = setting(
        5, doc="Consensus iterations L per sensing step (0 = no consensus).", lo=0, hi=1000
    )
    weights: str = setting(
        "paper",
        doc='``"paper"`` (``1 / (1 + d(i))``) or ``"metropolis"``.',
        choices=CONSENSUS_WEIGHTS,
    )
    gate_prob: float = setting(
        0.999,
        doc="Gate probability of the track-to-track association.",
        lo=0.0,
        hi=1.0,
        lo_open=True,
        hi_open=True,
    )
    p_loss: float = setting(
        0.0,
        doc="Probability that a link's messages are lost in one consensus iteration: "
        "independent per link, per iteration and per sensing step; a lost link is lost both "
        "ways, and the weights are those of the links that worked. ``0`` (the default) is "
        "static: no draw, the fault-free program; any other value is data.",
        lo=0.0,
        hi=1.0,
    )
    dropout: tuple[tuple[int, float, float], ...] = setting(
        (),
        kind="custom",
        doc="Intervals in which an agent is out of the network, rows ``[agent, t_start, t_end]``: "
        "the agent has no link at the sensing instants ``t`` with ``t_start <= t < t_end``; it "
        "keeps tracking on its own and rejoins after. The agent indices are static, the times "
        "data.",
        allows=f"at most {DROPOUTS_MAX} rows; agent an integer index of the scenario's agents, "
        f"0 <= t_start < t_end <= {TIME_MAX:g} (s)",
    )
    max_tracks_per_message: int = setting(
        0,
        doc="Bandwidth: at most this many tracks per message (``0`` = unlimited): each agent "
        "sends, in every iteration, the shared tracks of smallest position-covariance trace "
        "(ties: lower slot first).",
        lo=0,
        hi=256,
    )
    max_neighbours: int = setting(
        0,
        doc="Most links per agent (``0`` = no limit, the paper): each agent keeps its "
        "``max_neighbours`` nearest neighbours in range (ties: lower index first) and a link is "
        "used when both ends keep it (:func:`jaxmtt.consensus.graph.cap_degree`); the consensus "
        "then visits that many neighbours instead of every agent (static: the cost of a large "
        "fleet). The planner's information fidelity models the uncapped graph (the ``tracker`` "
        "fidelity, which runs the closed loop's scan, the capped one).",
        lo=0,
        hi=AGENTS_MAX,
    )

    def _check(self) -> None:
        o = "consensus"
        rows = check_sequence(o, "dropout", self.dropout, "a list of rows [agent, t_start, t_end]")
        if len(rows) > DROPOUTS_MAX:
            raise ConfigError(
                o, "dropout", f" has {len(rows)} rows: allowed at most {DROPOUTS_MAX}"
            )
        out = []
        for k, row in enumerate(rows):
            row = check_sequence(o, ("dropout", k), row, "a row [agent, t_start, t_end]")
            if len(row) != 3:
                raise ConfigError(
                    o,
                    ("dropout", k),
                    f" = {show_value(row)} must be a row [agent, t_start, t_end] (3 numbers), "
                    f"got {len(row)}",
                )
            agent = check_number(
                o, ("dropout", k, 0), row[0], lo=0, hi=AGENTS_MAX - 1, integer=True
            )
            t0 = check_float(o, ("dropout", k, 1), row[1], lo=0.0, hi=TIME_MAX)
            t1 = check_float(o, ("dropout", k, 2), row[2], lo=0.0, hi=TIME_MAX)
            if not t0 < t1:
                raise ConfigError(
                    o,
                    ("dropout", k),
                    f" = {show_value(row)}: need t_start < t_end (the agent is out of the "
                    "network for t_start <= t < t_end)",
                )
            out.append((int(agent), t0, t1))
        set_field(self, "dropout", tuple(out))

    @property
    def faults(self) -> bool:
        """Whether any communication fault is set (loss, dropout or a bandwidth limit)."""
        return bool(
            self.dropout
            or self.max_tracks_per_message
            or not (isinstance(self.p_loss, float) and self.p_loss == 0.0)
        )


#: Cells of the undetected-target map per axis, at most (``search.cells_x``, ``cells_y``).
SEARCH_CELLS_MAX = 512
#: Half-width (cells) of the planner's window of the map, at most.
SEARCH_PLAN_CELLS_MAX = 32


@section("search")
class SearchConfig:
    """The undetected-target map (search and track, ``docs/search.md``).

    Each agent holds an intensity ``lambda`` of the targets nobody has detected on a grid of
    ``cells_x * cells_y`` cells over the map (``cells_x = 0``, the default: no map, the
    scenario runs as before). Every sensing step the map is predicted (diffusion and births),
    every camera's look multiplies a cell by ``1 - p_d * seen`` (``tracker.p_d``; ``seen``: the
    fraction of the cell inside the field of view times the fraction not occluded), and
    neighbours fuse their maps with the tracks. The planner's search term and the base
    policy's ``planner.search = "map"`` read it.
    """

    cells_x: int = setting(
        0,
        doc="Cells along x (0: no map). The cell is ``(x_max - x_min) / cells_x`` wide: static "
        "(it fixes the map's shape), with ``cells_y``.",
        lo=0,
        hi=SEARCH_CELLS_MAX,
    )
    cells_y: int = setting(
        0,
        doc="Cells along y (0 with ``cells_x = 0``).",
        lo=0,
        hi=SEARCH_CELLS_MAX,
    )
    prior_targets: float | None = setting(
        None,
        kind="float",
        optional=True,
        doc="Expected number of targets nobody has detected at t = 0, spread uniformly over the "
        "map. ``None``: the scenario's number of targets.",
        lo=0.0,
        hi=1e6,
    )
    birth_rate: float = setting(
        0.0,
        doc="Expected targets born per second (the map gains ``birth_rate * dt`` per sensing "
        "step, spread over the cells of ``births``).",
        lo=0.0,
        hi=1e6,
    )
    births: str = setting(
        "uniform",
        doc='Where births happen: ``"uniform"`` over the map or on the ``"border"`` cells.',
        choices=SEARCH_BIRTHS,
    )
    diffusion: float = setting(
        5.0,
        doc="Diffusion coefficient ``D`` (m^2/s) of the prediction: per sensing step each cell "
        "gives ``D dt / w^2`` of its mass to each neighbour along an axis of cell width ``w`` "
        "(the variance of a random walk, ``2 D dt`` per axis; reflected at the map's borders, "
        "so the mass is kept). At most 0.25 per neighbour: larger values are clipped.",
        lo=0.0,
        hi=1e6,
    )
    fusion: str = setting(
        "geometric",
        doc="How an agent fuses its neighbours' maps in each consensus iteration: "
        '``"geometric"`` (default: the consensus weights\' average of ``log lambda``, the KLA '
        'of Poisson intensities, as the tracks\' consensus) or ``"min"`` (cellwise minimum: a '
        "cell anyone has looked at is low). The default by measurement: on ``swarm`` its map "
        "is calibrated within +6 targets where the minimum's is -13 (``docs/results.md``).",
        choices=SEARCH_FUSION,
    )
    lost: str = setting(
        "return",
        doc='A deleted confirmed track: ``"return"`` puts its target back in the map (one '
        'target in the cell of its last estimate) or ``"drop"``.',
        choices=SEARCH_LOST,
    )
    plan_cells: int = setting(
        4,
        doc="Half-width (cells) of the window of the map the planner imagines around each "
        "planning agent: ``(2 plan_cells + 1)^2`` cells per agent (static).",
        lo=0,
        hi=SEARCH_PLAN_CELLS_MAX,
    )

    def _check(self) -> None:
        o = "search"
        if (self.cells_x == 0) != (self.cells_y == 0):
            raise ConfigError(
                o,
                "cells_y" if self.cells_x else "cells_x",
                f" = 0 while the other axis has {self.cells_x or self.cells_y} cells: allowed "
                "both 0 (no map) or both >= 1",
            )

    @property
    def enabled(self) -> bool:
        """Whether the scenario has an undetected-target map."""
        return self.cells_x > 0


#: The ``[search]`` values of the first published search results (``docs/results.md``, "Search
#: and track", 2026-12-24): a field at this value stays out of :meth:`Scenario.config_hash`, so
#: those results keep their hash; ``fusion`` was ``"min"`` then, the default is now
#: ``"geometric"`` (measured there). A scenario without a map leaves the whole section out.
SEARCH_HASH_NEUTRAL = {
    "cells_x": 0,
    "cells_y": 0,
    "prior_targets": None,
    "birth_rate": 0.0,
    "births": "uniform",
    "diffusion": 5.0,
    "fusion": "min",
    "lost": "return",
    "plan_cells": 4,
}


@section("planner")
class PlannerConfig:
    """Rollout planner settings (the planner itself lives in :mod:`jaxmtt.planning`)."""

    horizon: int = setting(5, doc="Rollout horizon N (epochs).", lo=1, hi=100)
    samples: int = setting(50, doc="Monte Carlo belief samples per Q-value.", lo=1, hi=100_000)
    reward: str = setting(
        "pos_cov_trace",
        doc='``"pos_cov_trace"`` (minus the trace of the position covariances: the authors\' '
        'code, default) or ``"info_trace"`` (the trace of the information matrices: the paper\'s '
        'eq. 6); see ``docs/planning.md``, "Which reward".',
        choices=REWARDS,
    )
    fidelity: str = setting(
        "information",
        doc='``"information"`` (the paper\'s perfectly associated imagined sightings) or '
        '``"tracker"`` (imagined scans with misses, noise and false alarms, associated by JPDA '
        "inside the rollout: ``rollout_scan``, ``rollout_association``; "
        '``docs/planning.md``, "The tracker fidelity").',
        choices=FIDELITIES,
    )
    population: int = setting(
        16,
        doc="Differential Evolution population per agent, with ``population * samples`` at most "
        "10^7 rollouts per Q-value call.",
        lo=4,
        hi=100_000,
    )
    generations: int = setting(10, doc="DE generations.", lo=1, hi=100_000)
    de_f: float = setting(0.8, doc="DE differential weight F.", lo=0.0, lo_open=True, hi=2.0)
    de_cr: float = setting(0.9, doc="DE crossover probability CR.", lo=0.0, hi=1.0)
    strategy: str = setting("rand1bin", doc="The DE mutation strategy.", choices=DE_STRATEGIES)
    all_at_once_population_per_dim: int = setting(
        8,
        doc="Population of the joint (all-agents-at-once) problem per decision dimension (2 per "
        "agent): the joint DE of 3 agents has 8 * 6 = 48 members by default (the population "
        "grows with the dimension of the joint space).",
        lo=2,
        hi=100_000,
    )
    belief_tracks: int = setting(
        6,
        doc="Track slots of the planning belief (the confirmed tracks are compacted into this "
        "many slots; which are kept when there are more: ``belief_select``).",
        lo=1,
        hi=256,
    )
    base_policy_sign: str = setting(
        "toward",
        doc='``"toward"`` (fly toward the chosen track, our default) or ``"paper"`` (the paper\'s '
        "printed equation, which points away from it).",
        choices=BASE_POLICY_SIGNS,
    )
    search: str = setting(
        "uncertain",
        doc='Base policy with no track within ``d0``: ``"uncertain"`` (fly toward the most '
        'uncertain track anywhere in the agent\'s picture), ``"none"`` (hover) or ``"map"`` '
        "(toward the most detectable mass of the agent's undetected-target map per period of "
        'flight, ``[search]``; with no mass, as ``"uncertain"``; ``docs/search.md``).',
        choices=SEARCH,
        allows='"uncertain", "none" or "map" ("map" needs the map: search.cells_x > 0)',
    )
    coverage: str = setting(
        "hover",
        doc='Base policy of the closed loop with no track at all: ``"hover"``, ``"bounce"`` '
        '(straight flight reflected off the map\'s borders) or ``"lawnmower"`` (a '
        "boustrophedon sweep, row by row, of the agent's own region of the map: the "
        "rectangle around its start, ``docs/planning.md``).",
        choices=COVERAGE,
    )
    terminal: str = setting(
        "none",
        doc='Terminal cost of the Q-value at the end of the horizon: ``"none"`` or ``"mwtp"`` '
        "(the authors' multiple weighted trace penalty, see ``docs/planning.md``).",
        choices=TERMINALS,
    )
    mwtp_gamma: float = setting(
        0.5,
        doc="Weight ``gamma`` of the MWTP penalty ``gamma * distance * tr(P_pos)`` (1/m^2 per m "
        "for the ``pos_cov_trace`` reward).",
        lo=0.0,
        hi=1e6,
    )
    rollout_alpha: str = setting(
        "divide",
        doc='How the imagined cameras use the sensing quality ``alpha``: ``"divide"`` (the '
        "paper's ``R = alpha R_0``, so ``R^-1 = R_0^-1 / alpha``) or ``\"cancel\"`` (the authors' "
        "rollout multiplies ``R^-1`` by ``alpha``, which cancels it: every imagined camera has "
        "``alpha = 1``).",
        choices=ROLLOUT_ALPHA,
    )
    rollout_fusion: str = setting(
        "consensus",
        doc='How the imagined sightings are fused: ``"consensus"`` (the closed loop\'s '
        'consensus, ``W^L`` on the imagined proximity graph) or ``"central"`` (the authors\' '
        "rollout: every sighting adds its full information to one shared belief).",
        choices=ROLLOUT_FUSION,
        allows='"consensus" or "central" ("central" needs fidelity = "information")',
    )
    reward_every: str = setting(
        "epoch",
        doc='How often the imagined rollout steps, observes and collects the reward: ``"epoch"`` '
        "(once per control period: the authors' code, whose sample step is ``dt * factor = "
        '1 s``) or ``"sensing_step"`` (at the sensing rate, as the closed loop senses; '
        "``steps_per_epoch`` times the work).",
        choices=REWARD_EVERY,
    )
    nbo_population_per_dim: int = setting(
        4,
        doc="DE population of the NBO policies per decision dimension: an agent's plan has "
        "``2 N`` dimensions (``4 * 10 = 40`` members at the default horizon 5), the team's "
        '``2 n N`` (see ``docs/planning.md``, "NBO").',
        lo=1,
        hi=10_000,
    )
    nbo_generations: int = setting(20, doc="DE generations of the NBO policies.", lo=1, hi=100_000)
    belief_select: str = setting(
        "uncertain",
        doc="Which confirmed tracks fill the ``belief_tracks`` slots when there are more: "
        '``"uncertain"`` (drop the most certain; default) or ``"near"`` (keep those nearest to '
        "the planning agent: a local belief for large fleets, docs/planning.md).",
        choices=BELIEF_SELECT,
    )
    search_reward: str = setting(
        "none",
        doc='The planner\'s search term: ``"none"`` or ``"gospa"`` (every imagined step adds '
        "``-(c^2 / 2) * sum_cells lambda``, GOSPA's cost of the targets nobody has detected, with "
        "``c = search_cutoff``; the imagined cameras update the map along the rollout; "
        "``docs/search.md``).",
        choices=SEARCH_REWARDS,
        allows='"none" or "gospa" ("gospa" needs the map: search.cells_x > 0)',
    )
    search_cutoff: float = setting(
        40.0,
        doc="GOSPA cut-off ``c`` (m) of the search term: a target nobody has detected costs "
        "``c^2 / 2`` per imagined step (the OSPA/GOSPA cut-off of the reports, 40 m).",
        lo=0.0,
        lo_open=True,
        hi=LENGTH_MAX,
    )
    rollout_scan: str = setting(
        "sim",
        doc="Tracker fidelity: what the imagined scans' detection probability, noise and false "
        'alarms are: ``"sim"`` (the simulated sensors: ``sim.p_d``, ``sim.noise_scale``, '
        '``sim.clutter_rate``) or ``"tracker"`` (the tracker\'s model: ``tracker.p_d``, noise '
        "``R``, ``tracker.clutter_density``). The imagined tracker always associates with the "
        "tracker's ``p_d``, ``p_g`` and ``clutter_density``.",
        choices=ROLLOUT_SCAN,
    )
    rollout_association: str = setting(
        "lbp",
        doc='Tracker fidelity: how the imagined tracker associates: ``"lbp"`` (loopy belief '
        'propagation, ``rollout_lbp_iterations`` sweeps) or ``"exact"`` (exact JPDA; its cost '
        "grows as ``2^min(belief_tracks, belief_tracks + rollout_clutter_slots)``).",
        choices=ASSOCIATIONS,
    )
    rollout_lbp_iterations: int = setting(
        5,
        doc="Tracker fidelity: LBP sweeps of the imagined association (0: independent PDA per "
        "track).",
        lo=0,
        hi=1000,
    )
    rollout_clutter_slots: int = setting(
        4,
        doc="Tracker fidelity: the most false alarms an imagined scan holds (their number is "
        "Poisson, capped here; ``scenario check`` warns when the cap cuts more than 1 % of the "
        "rate's mass). No slots when the imagined clutter rate is 0.",
        lo=0,
        hi=64,
    )
    local_agents: int = setting(
        0,
        doc="The fleet an agent imagines in its rollout (agent-by-agent and greedy): ``0`` "
        "(default, the paper) every agent; ``m > 0`` the planning agent and its ``m - 1`` nearest "
        "(ties: lower index), whose consensus runs on their own graph and whose mean reward is "
        "the Q-value (a local fleet for large fleets: the cost of the per-agent rollout grows as "
        "the square of the imagined agents; ``docs/planning.md``). At least the number of "
        "agents: every agent.",
        lo=0,
        hi=AGENTS_MAX,
    )

    optimizer: str = setting(
        "de",
        doc='How the rollout planners search their actions: ``"de"`` (Differential Evolution on '
        'the Q-value, the paper), ``"gradient"`` (projected Adam ascent on the soft Q-value from '
        "``gradient_starts`` starts, every iterate scored with the Q-value) or "
        '``"de+gradient"`` (DE, then gradient steps from its best too); ``docs/planning.md``, '
        '"The gradient optimiser".',
        choices=OPTIMIZERS,
    )
    gradient_steps: int = setting(
        5,
        doc="Gradient optimiser: ascent steps per start (the defaults, 5 steps from 2 starts, "
        "cost 2.1-2.5x DE's default agent-by-agent turn on the lot and in the forest: "
        "``benchmarks/bench_gradient.py``).",
        lo=1,
        hi=10_000,
    )
    gradient_starts: int = setting(
        2,
        doc="Gradient optimiser: starts per optimisation: the DE's seeds (the base action; "
        "NBO: the base plan's flown and constant velocities), the action flown last (MCR), DE's "
        "best (``de+gradient``), and uniform draws in the box for the rest (at least the fixed "
        "ones).",
        lo=1,
        hi=1024,
    )
    gradient_lr: float = setting(
        0.3,
        doc="Gradient optimiser: Adam's step size as a fraction of each agent's ``v_max`` (0.3 "
        "by measurement: at 0.1 five steps stay too near their starts, "
        '``benchmarks/README.md``, "The gradient optimiser").',
        lo=0.0,
        lo_open=True,
        hi=2.0,
    )
    soft_edge: float = setting(
        2.0,
        doc="Gradient optimiser: width (m) of the soft Q-value's logistic FoV and ``d0`` edges "
        "at the first step, annealed geometrically to ``soft_edge_final`` at the last.",
        lo=0.0,
        lo_open=True,
        hi=LENGTH_MAX,
    )
    soft_edge_final: float = setting(
        0.25,
        doc="Gradient optimiser: the edge width (m) at the last step (at most ``soft_edge``).",
        lo=0.0,
        lo_open=True,
        hi=LENGTH_MAX,
    )
    soft_choice: float = setting(
        0.2,
        doc="Gradient optimiser: temperature of the soft base policy's choice (a softmax of "
        "``-log tr(Omega)``) at the first step, annealed with the edge.",
        lo=0.0,
        lo_open=True,
        hi=100.0,
    )

    def _check(self) -> None:
        o = "planner"
        if self.soft_edge_final > self.soft_edge:
            raise ConfigError(
                o,
                "soft_edge_final",
                f" = {self.soft_edge_final} is above soft_edge = {self.soft_edge}: allowed "
                f"(0, soft_edge]",
            )
        if self.population * self.samples > ROLLOUTS_MAX:
            raise ConfigError(
                o,
                "population",
                f" = {self.population} times samples = {self.samples} is "
                f"{self.population * self.samples} imagined rollouts per Q-value call: allowed at "
                f"most {ROLLOUTS_MAX}",
            )
        if self.rollout_fusion == "central" and self.fidelity == "tracker":
            raise ConfigError(
                o,
                "rollout_fusion",
                " = 'central' needs fidelity = 'information': the tracker fidelity's agents "
                "each track their own scans and fuse them by consensus (allowed: 'consensus' "
                "with fidelity = 'tracker')",
            )
        if self.fidelity == "tracker" and self.rollout_association == "exact":
            k = self.belief_tracks
            if k > EXACT_JPDA_MAX:
                raise ConfigError(
                    o,
                    "rollout_association",
                    f" = 'exact' enumerates 2^min(tracks, measurements) events: belief_tracks = "
                    f"{k} is above {EXACT_JPDA_MAX} (allowed: 'lbp', or belief_tracks <= "
                    f"{EXACT_JPDA_MAX})",
                )
