"""Every choice a setting offers, and the static limits the kernels share with the checks.

Defined once here: the configuration checks a value against these tuples and the kernels that
branch on the value import the same tuple (``consensus/graph.py``, ``planning/de.py``,
``planning/base_policy.py``, ...), so a new choice is added in one place. The order of each
tuple is the order error messages list the choices in.
"""

from __future__ import annotations

__all__ = [
    "ASSOCIATIONS",
    "BASE_POLICY_SIGNS",
    "BELIEF_SELECT",
    "CONFIRMED_DELETION",
    "CONSENSUS_WEIGHTS",
    "COVERAGE",
    "DE_STRATEGIES",
    "EXACT_JPDA_MAX",
    "FIDELITIES",
    "FOREST_COUNTS",
    "LBP_MEAS_MAX",
    "MEAS_OVERFLOW",
    "OPTIMIZERS",
    "REWARDS",
    "REWARD_EVERY",
    "ROLLOUT_ALPHA",
    "ROLLOUT_FUSION",
    "ROLLOUT_SCAN",
    "SEARCH",
    "SEARCH_BIRTHS",
    "SEARCH_FUSION",
    "SEARCH_LOST",
    "SEARCH_REWARDS",
    "TERMINALS",
    "TRUTH_KINDS",
]

#: ``tracker.association``: exact JPDA (dynamic programming) or loopy belief propagation.
ASSOCIATIONS = ("exact", "lbp")
#: Largest scan the exact JPDA accepts, ``min(tracks, measurements)`` (its cost is exponential):
#: the bound of ``tracker.max_meas`` with ``association = "exact"`` and the kernel's static
#: shape check (:data:`jaxmtt.filters.jpda.EXACT_HARD_LIMIT`).
EXACT_JPDA_MAX = 16
#: Largest ``tracker.max_meas`` with ``association = "lbp"``.
LBP_MEAS_MAX = 256
#: ``tracker.confirmed_deletion``: the paper's M-of-N misses, or never (the authors' code).
CONFIRMED_DELETION = ("misses", "never")
#: ``tracker.meas_overflow``: a scan must fit its slots, or keeps a random subset.
MEAS_OVERFLOW = ("error", "drop")
#: ``consensus.weights``: the paper's ``1 / (1 + d(i))`` or Metropolis.
CONSENSUS_WEIGHTS = ("paper", "metropolis")
#: ``planner.reward``.
REWARDS = ("info_trace", "pos_cov_trace")
#: ``planner.fidelity``.
FIDELITIES = ("information", "tracker")
#: ``planner.strategy``: the Differential Evolution mutation.
DE_STRATEGIES = ("rand1bin", "best1bin")
#: ``planner.optimizer``: Differential Evolution, projected gradient ascent on the soft Q-value
#: (``jaxmtt.planning.optimize``), or DE followed by gradient steps from its best.
OPTIMIZERS = ("de", "gradient", "de+gradient")
#: ``planner.base_policy_sign``: toward the chosen track, or the paper's printed sign.
BASE_POLICY_SIGNS = ("toward", "paper")
#: ``planner.search``: the base policy with no track within ``d0`` (``"map"``: toward the most
#: detectable mass of the undetected-target map, ``[search]``).
SEARCH = ("uncertain", "none", "map")
#: ``search.births``: where the undetected-target map's births happen.
SEARCH_BIRTHS = ("uniform", "border")
#: ``search.fusion``: how neighbours' undetected-target maps are fused.
SEARCH_FUSION = ("min", "geometric")
#: ``search.lost``: what a deleted confirmed track leaves in its agent's map.
SEARCH_LOST = ("return", "drop")
#: ``planner.search_reward``: the planner's search term.
SEARCH_REWARDS = ("none", "gospa")
#: ``planner.coverage``: the closed loop's base policy with no track at all.
COVERAGE = ("hover", "bounce", "lawnmower")
#: ``planner.terminal``: the Q-value's terminal cost.
TERMINALS = ("none", "mwtp")
#: ``planner.rollout_alpha``: how the imagined cameras use ``alpha``.
ROLLOUT_ALPHA = ("divide", "cancel")
#: ``planner.rollout_fusion``: consensus or the authors' central fusion.
ROLLOUT_FUSION = ("consensus", "central")
#: ``planner.rollout_scan``: where the tracker fidelity's imagined scans take their ``p_d``,
#: noise and clutter from: the simulated sensors or the tracker's model.
ROLLOUT_SCAN = ("sim", "tracker")
#: ``planner.reward_every``: the imagined rollout's step.
REWARD_EVERY = ("epoch", "sensing_step")
#: ``planner.belief_select``: which confirmed tracks fill the planning belief.
BELIEF_SELECT = ("uncertain", "near")
#: ``truth.kind``.
TRUTH_KINDS = ("route", "levy", "replay")
#: ``map.forest.count``: how a forest's number of circles is drawn.
FOREST_COUNTS = ("poisson", "fixed")
