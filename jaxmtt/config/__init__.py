"""Static configuration: frozen, hashable dataclasses validated at construction.

Everything here is plain Python (no arrays), so configurations can be ``jax.jit`` static
arguments and dictionary keys, and every bad value is reported *before* anything is traced or
compiled. Errors name the field, the value and the allowed range.

The package, bottom-up (``docs/design.md``, "Configuration"):

* :mod:`~jaxmtt.config.errors` and :mod:`~jaxmtt.config.checks`: :class:`ConfigError` (a
  ``ValueError`` carrying the field path inside the object that raised it, so that the TOML
  loader can re-word it with the key path as written in the file), the bounds and the checks;
* :mod:`~jaxmtt.config.choices`: every choice tuple, imported by the kernels that branch on it;
* :mod:`~jaxmtt.config.fields`: the declarative layer: one :func:`setting` line per field
  gives its default, range or choices and doc, from which :func:`section` generates the checks,
  ``to_dict`` and the docstrings, and :func:`settings_reference` ``docs/settings.md``;
* :mod:`~jaxmtt.config.sections` (:class:`SensorConfig`, :class:`AgentConfig`,
  :class:`TrackerConfig`, :class:`SimConfig`, :class:`ConsensusConfig`, :class:`PlannerConfig`),
  :mod:`~jaxmtt.config.map_truth` (:class:`MapConfig`, :class:`ForestConfig`,
  :class:`RouteConfig`, :class:`TruthConfig`), :mod:`~jaxmtt.config.replay` (the one replay
  parser) and :mod:`~jaxmtt.config.scenario` (the whole :class:`Scenario`);
* :mod:`~jaxmtt.config.toml_io` (TOML files, dictionaries and names:
  :func:`load_scenario`), :mod:`~jaxmtt.config.builtin_scenarios` (:func:`builtin`) and
  :mod:`~jaxmtt.config.scenario_checks` (warnings about valid but suspicious settings).

Sequences are stored as tuples and numbers typed ``float`` are stored as Python floats (``20``
becomes ``20.0``), so equal configurations compare, hash and serialise equally.
"""

from jaxmtt.config.builtin_scenarios import builtin, builtin_description, list_builtins
from jaxmtt.config.checks import (
    AGENTS_MAX,
    COORD_MAX,
    DT_MAX,
    LENGTH_MAX,
    PERIOD_MAX,
    ROLLOUTS_MAX,
    SPEED_MAX,
    STEPS_MAX,
    check_bool,
    check_choice,
    check_covariance,
    check_interval,
    check_number,
    check_point,
)
from jaxmtt.config.choices import *  # noqa: F403 - the choice tuples, listed in choices.__all__
from jaxmtt.config.choices import __all__ as _choices
from jaxmtt.config.errors import (
    ConfigError,
    FieldPath,
    ScenarioError,
    ScenarioWarning,
    format_key_path,
    show_value,
)
from jaxmtt.config.fields import (
    Rule,
    check_field,
    rules,
    section,
    setting,
    settings_reference,
)
from jaxmtt.config.map_truth import (
    FOREST_CAPACITY_MAX,
    FOREST_OVERFLOW_MAX,
    FOREST_PROPOSALS_MAX,
    ForestConfig,
    MapConfig,
    RouteConfig,
    TruthConfig,
    forest_capacity,
    poisson_tail,
    polygon_simplicity_problem,
)
from jaxmtt.config.replay import REPLAY_COLUMNS, ReplayData, read_replay_data
from jaxmtt.config.scenario import HASH_NEUTRAL_DEFAULTS, Scenario
from jaxmtt.config.sections import (
    COMMS_FAULT_DEFAULTS,
    DROPOUTS_MAX,
    SEARCH_HASH_NEUTRAL,
    TIME_MAX,
    AgentConfig,
    ConsensusConfig,
    PlannerConfig,
    SearchConfig,
    SensorConfig,
    SimConfig,
    TrackerConfig,
)
from jaxmtt.config.toml_io import (
    load_scenario,
    read_scenario_file,
    scenario_from_dict,
    scenario_to_toml,
    schema_keys,
)

#: The TOML tables of a scenario file and the section each declares (``docs/settings.md``).
TABLES = {
    "[[agents]]": AgentConfig,
    "[map]": MapConfig,
    "[map.forest]": ForestConfig,
    "[truth]": TruthConfig,
    "[[truth.routes]]": RouteConfig,
    "[sim]": SimConfig,
    "[tracker]": TrackerConfig,
    "[consensus]": ConsensusConfig,
    "[planner]": PlannerConfig,
    "[search]": SearchConfig,
}


def settings_markdown() -> str:
    """The text of ``docs/settings.md``: every setting of a scenario file, from its declaration."""
    head = (
        "# Settings reference\n\n"
        "Every key of a scenario file's tables, its default, what it allows and what it means. "
        "Generated from the declarations in `jaxmtt/config/sections.py` and "
        "`jaxmtt/config/map_truth.py` (one `setting(...)` line per field, which also generates "
        "the checks): do not edit by hand; regenerate with\n\n"
        "```bash\n"
        "python -c \"import jaxmtt.config as c; print(c.settings_markdown(), end='')\" "
        "> docs/settings.md\n"
        "```\n\n"
        "`tests/test_config_fields.py` fails when this page and the declarations differ. Top-level "
        "keys (`name`, `base`, `target_sigma_a`), `add_*` arrays, cross-field rules and the format "
        "are in [scenario.md](scenario.md).\n\n"
    )
    return head + settings_reference(TABLES)


__all__ = [
    *_choices,
    "AGENTS_MAX",
    "COMMS_FAULT_DEFAULTS",
    "COORD_MAX",
    "DROPOUTS_MAX",
    "DT_MAX",
    "FOREST_CAPACITY_MAX",
    "FOREST_OVERFLOW_MAX",
    "FOREST_PROPOSALS_MAX",
    "HASH_NEUTRAL_DEFAULTS",
    "SEARCH_HASH_NEUTRAL",
    "LENGTH_MAX",
    "PERIOD_MAX",
    "REPLAY_COLUMNS",
    "ROLLOUTS_MAX",
    "SPEED_MAX",
    "STEPS_MAX",
    "TABLES",
    "TIME_MAX",
    "AgentConfig",
    "ConfigError",
    "ConsensusConfig",
    "FieldPath",
    "ForestConfig",
    "MapConfig",
    "PlannerConfig",
    "SearchConfig",
    "ReplayData",
    "RouteConfig",
    "Rule",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "SensorConfig",
    "SimConfig",
    "TrackerConfig",
    "TruthConfig",
    "builtin",
    "builtin_description",
    "check_bool",
    "check_choice",
    "check_covariance",
    "check_field",
    "check_interval",
    "check_number",
    "check_point",
    "forest_capacity",
    "format_key_path",
    "list_builtins",
    "load_scenario",
    "poisson_tail",
    "polygon_simplicity_problem",
    "read_replay_data",
    "read_scenario_file",
    "rules",
    "scenario_from_dict",
    "scenario_to_toml",
    "schema_keys",
    "section",
    "setting",
    "settings_markdown",
    "settings_reference",
    "show_value",
]
