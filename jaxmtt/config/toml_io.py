"""Reading and writing scenarios: TOML files, dictionaries and built-in names.

The format is documented in ``docs/scenario.md``. In short: top-level ``name``, ``base`` (a
built-in to start from) and ``target_sigma_a``; tables ``[map]``, ``[truth]``, ``[sim]``,
``[tracker]``, ``[consensus]``, ``[planner]`` whose keys are the fields of the matching dataclass
in :mod:`jaxmtt.config`; arrays of tables ``[[agents]]`` (flat: ``start``, ``fov``, ``alpha``,
``r0``, ``v_max``, ``v0``, ``d0``) and ``[[truth.routes]]``.

With ``base``, tables merge key by key (``[map.forest]`` too); an array given in the file
(``agents``, ``truth.routes``, ``map.rects``, ``map.polygons``, ``map.circles``) replaces the
base's, and ``add_agents``, ``truth.add_routes``, ``map.add_rects``, ``map.add_polygons``,
``map.add_circles`` append to it.

Every problem raises :class:`jaxmtt.config.ScenarioError` naming the source, the key path as
written in the file (``agents[1].fov``; indices count from 0 within the array where the entry was
written), the value and what is allowed. Checks run in two passes: TOML keys and types here, then
ranges and cross-field rules in the dataclasses, whose :class:`jaxmtt.config.ConfigError` is
re-worded with the file's key path. Plain Python: nothing here imports JAX.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import tomllib
import warnings
from collections.abc import Mapping
from typing import Any

from jaxmtt.config.builtin_scenarios import builtin, list_builtins
from jaxmtt.config.errors import (
    ConfigError,
    ScenarioError,
    ScenarioWarning,
    format_key_path,
    show_value,
)
from jaxmtt.config.map_truth import ForestConfig, MapConfig, RouteConfig, TruthConfig
from jaxmtt.config.scenario import Scenario
from jaxmtt.config.sections import (
    COMMS_FAULT_DEFAULTS,
    AgentConfig,
    ConsensusConfig,
    PlannerConfig,
    SearchConfig,
    SensorConfig,
    SimConfig,
    TrackerConfig,
)

__all__ = [
    "ScenarioError",
    "load_scenario",
    "read_scenario_file",
    "scenario_from_dict",
    "scenario_to_toml",
    "schema_keys",
]


# ---------------------------------------------------------------------------------------------
# A small schema of TOML types
# ---------------------------------------------------------------------------------------------


def _toml_type(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int):
        return "an integer"
    if isinstance(v, float):
        return "a float"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list | tuple):
        return "an array"
    if isinstance(v, Mapping):
        return "a table"
    if v is None:
        return "nothing (null)"
    return f"a {type(v).__name__}"


def _join(prefix: str, key: str | int) -> str:
    return format_key_path((prefix, key)) if prefix else format_key_path((key,))


class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def error(self, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {msg}")

    def type_error(self, path: str, value: Any, desc: str, got: str | None = None) -> ScenarioError:
        got = got or _toml_type(value)
        return self.error(f"{path} = {show_value(value)}: expected {desc}, got {got}")


class _Spec:
    """A value type: ``desc`` is how messages say what is allowed."""

    desc = "any value"

    def check(self, value: Any, path: str, ctx: _Ctx) -> Any:
        return value


class _Any(_Spec):
    """No TOML-level check: the dataclass validates (and names the choices)."""


class _Scalar(_Spec):
    def __init__(self, kind: str):
        self.kind = kind
        self.desc = {
            "number": "a number",
            "integer": "an integer",
            "string": "a string",
            "boolean": "a boolean (true or false)",
        }[kind]

    def check(self, value: Any, path: str, ctx: _Ctx) -> Any:
        if self.kind == "number":
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if ok and not math.isfinite(value):
                raise ctx.error(f"{path} = {show_value(value)}: expected a finite number")
        elif self.kind == "integer":
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif self.kind == "string":
            ok = isinstance(value, str)
        else:
            ok = isinstance(value, bool)
        if not ok:
            raise ctx.type_error(path, value, self.desc)
        return value


class _Optional(_Spec):
    """``None`` (possible in dictionaries, not in TOML) or the inner type."""

    def __init__(self, inner: _Spec):
        self.inner = inner
        self.desc = inner.desc

    def check(self, value: Any, path: str, ctx: _Ctx) -> Any:
        return None if value is None else self.inner.check(value, path, ctx)


class _Array(_Spec):
    def __init__(self, elem: _Spec, desc: str, length: int | None = None):
        self.elem = elem
        self.desc = desc
        self.length = length

    def check(self, value: Any, path: str, ctx: _Ctx) -> Any:
        if not isinstance(value, list | tuple):
            raise ctx.type_error(path, value, self.desc)
        if self.length is not None and len(value) != self.length:
            raise ctx.type_error(path, value, self.desc, f"an array of {len(value)} elements")
        return [self.elem.check(v, _join(path, i), ctx) for i, v in enumerate(value)]


class _Table(_Spec):
    def __init__(self, keys: dict[str, _Spec], required: tuple[str, ...] = (), header: str = ""):
        self.keys = keys
        self.required = required
        self.header = header  # e.g. "[map]" for messages
        self.desc = f"a table {header}".strip()

    def check(self, value: Any, path: str, ctx: _Ctx, where: str | None = None) -> dict:
        if not isinstance(value, Mapping):
            raise ctx.type_error(path, value, self.desc)
        where = where or (f"in {self.header}" if self.header else "at the top level")
        out = {}
        for k, v in value.items():
            if k not in self.keys:
                allowed = list(self.keys)
                close = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                if not close:  # a key of a sub-table written one level too high?
                    homes = [
                        t.header
                        for t in self.keys.values()
                        if isinstance(t, _Table) and k in t.keys
                    ]
                    hint = f" (it belongs in {' or '.join(homes)})" if homes else ""
                raise ctx.error(f"unknown key '{k}' {where}{hint}; allowed: {', '.join(allowed)}")
            out[k] = self.keys[k].check(v, _join(path, k), ctx)
        for k in self.required:
            if k not in out or out[k] is None:
                raise ctx.error(
                    f"{_join(path, k)} is required but missing {where}: expected "
                    f"{self.keys[k].desc}"
                )
        return out


class _TableArray(_Spec):
    def __init__(self, table: _Table, header: str):
        self.table = table
        self.header = header  # "[[agents]]"
        self.desc = f"an array of tables {header}"

    def check(self, value: Any, path: str, ctx: _Ctx) -> list[dict]:
        if not isinstance(value, list | tuple):
            raise ctx.type_error(path, value, self.desc)
        out = []
        for i, v in enumerate(value):
            p = _join(path, i)
            if not isinstance(v, Mapping):
                raise ctx.type_error(p, v, f"a table (an entry of {self.header})")
            out.append(self.table.check(v, p, ctx, where=f"in {self.header} #{i + 1} ({p})"))
        return out


_NUMBER = _Scalar("number")
_INTEGER = _Scalar("integer")
_STRING = _Scalar("string")
_BOOLEAN = _Scalar("boolean")
_POINT = _Array(_NUMBER, "an array of 2 numbers [x, y]", 2)
_PAIR = _Array(_NUMBER, "an array of 2 numbers [low, high]", 2)
_RECT = _Array(_NUMBER, "an array of 4 numbers [x_min, x_max, y_min, y_max]", 4)
_RECTS = _Array(_RECT, "an array of rectangles [x_min, x_max, y_min, y_max]")
_POLYGON = _Array(_POINT, "an array of [x, y] vertices")
_POLYGONS = _Array(_POLYGON, "an array of polygons (arrays of [x, y] vertices)")
_CIRCLE = _Array(_NUMBER, "an array of 3 numbers [x, y, r]", 3)
_CIRCLES = _Array(_CIRCLE, "an array of circles [x, y, r]")
_DROPOUT = _Array(_NUMBER, "an array of 3 numbers [agent, t_start, t_end]", 3)
_DROPOUTS = _Array(_DROPOUT, "an array of dropout rows [agent, t_start, t_end]")
_MATRIX = _Array(_Array(_NUMBER, "an array of numbers (a matrix row)"), "a matrix (array of rows)")

# Dataclass annotation (a string under ``from __future__ import annotations``) -> TOML type.
# Strings are left to the dataclass, whose message names the allowed choices.
_BY_ANNOTATION: dict[str, _Spec] = {
    "float": _NUMBER,
    "int": _INTEGER,
    "bool": _BOOLEAN,
    "str": _Any(),
    "float | None": _Optional(_NUMBER),
    "int | None": _Optional(_INTEGER),
    "str | None": _Optional(_STRING),
    "tuple[float, float]": _PAIR,
    "tuple[float, float] | None": _Optional(_PAIR),
    "tuple[tuple[float, ...], ...] | None": _Optional(_MATRIX),
    "tuple[tuple[float, float, float, float], ...]": _RECTS,
    "tuple[tuple[tuple[float, float], ...], ...]": _POLYGONS,
    "tuple[tuple[float, float, float], ...]": _CIRCLES,
    "tuple[tuple[int, float, float], ...]": _DROPOUTS,
}


#: Declared kind (:class:`jaxmtt.config.fields.Rule`) -> TOML type; a choice is left to the
#: dataclass, whose message names the allowed strings.
_BY_KIND: dict[str, _Spec] = {"float": _NUMBER, "int": _INTEGER, "bool": _BOOLEAN}


def _key_spec(f: dataclasses.Field) -> _Spec:
    rule = f.metadata.get("rule")
    if rule is None or rule.kind == "custom":  # structured values: by their annotation
        return _BY_ANNOTATION.get(str(f.type), _Any())
    spec = _BY_KIND.get(rule.kind, _Any())
    return _Optional(spec) if rule.optional else spec


def flat_keys(cls: type) -> dict[str, _Spec]:
    return {f.name: _key_spec(f) for f in dataclasses.fields(cls)}


_AGENT = _Table(
    {
        "start": _POINT,
        "fov": _NUMBER,
        "alpha": _NUMBER,
        "r0": _NUMBER,
        "v_max": _NUMBER,
        "v0": _NUMBER,
        "d0": _Optional(_NUMBER),
    },
    required=("start",),
)
_ROUTE = _Table(
    {"start": _POINT, "end": _POINT, "waypoints": _Array(_POINT, "an array of [x, y] points")},
    required=("start", "end"),
)
_FOREST = _Table(flat_keys(ForestConfig), header="[map.forest]")
_MAP = _Table(
    {
        **flat_keys(MapConfig),
        "forest": _FOREST,
        "add_rects": _RECTS,
        "add_polygons": _POLYGONS,
        "add_circles": _CIRCLES,
    },
    header="[map]",
)
_TRUTH = _Table(
    {
        **flat_keys(TruthConfig),
        "routes": _TableArray(_ROUTE, "[[truth.routes]]"),
        "add_routes": _TableArray(_ROUTE, "[[truth.add_routes]]"),
        "replay_sha256": _STRING,
    },
    header="[truth]",
)
_SECTIONS: dict[str, type] = {
    "sim": SimConfig,
    "tracker": TrackerConfig,
    "consensus": ConsensusConfig,
    "planner": PlannerConfig,
    "search": SearchConfig,
}
_TOP = _Table(
    {
        "name": _STRING,
        "base": _STRING,
        "target_sigma_a": _NUMBER,
        "map": _MAP,
        "agents": _TableArray(_AGENT, "[[agents]]"),
        "add_agents": _TableArray(_AGENT, "[[add_agents]]"),
        "truth": _TRUTH,
        **{k: _Table(flat_keys(c), header=f"[{k}]") for k, c in _SECTIONS.items()},
    }
)


def schema_keys() -> dict[str, tuple[str, ...]]:
    """Every key the TOML format accepts, per table (``""`` = top level), for docs and tests."""
    out: dict[str, tuple[str, ...]] = {"": tuple(_TOP.keys), "agents": tuple(_AGENT.keys)}
    out["map"] = tuple(_MAP.keys)
    out["map.forest"] = tuple(_FOREST.keys)
    out["truth"] = tuple(_TRUTH.keys)
    out["truth.routes"] = tuple(_ROUTE.keys)
    for k in _SECTIONS:
        out[k] = tuple(_TOP.keys[k].keys)  # type: ignore[attr-defined]
    return out


# ---------------------------------------------------------------------------------------------
# Provenance: where each value came from, to word the dataclasses' errors
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Node:
    """A table (or array element) as written: its key path and where its keys came from."""

    prefix: str
    note: str = ""  # for the element itself, e.g. " (from base 'parking')"
    key_notes: dict[str, str] = dataclasses.field(default_factory=dict)
    children: dict[str, _Node | list[_Node]] = dataclasses.field(default_factory=dict)

    def locate(self, path: tuple[str | int, ...]) -> tuple[str, str]:
        """Key path and provenance note of a dataclass field path relative to this node."""
        node, i = self, 0
        while i < len(path):
            comp = path[i]
            child = node.children.get(comp) if isinstance(comp, str) else None
            if isinstance(child, _Node):
                node, i = child, i + 1
                continue
            if (
                isinstance(child, list)
                and i + 1 < len(path)
                and isinstance(path[i + 1], int)
                and 0 <= path[i + 1] < len(child)  # type: ignore[operator]
            ):
                node, i = child[path[i + 1]], i + 2  # type: ignore[index]
                continue
            break
        if i == len(path):
            return node.prefix, node.note
        key, rest = path[i], path[i + 1 :]
        keypath = _join(node.prefix, key) + format_key_path(("x", *rest))[1:]
        note = node.key_notes.get(key, " (default)") if isinstance(key, str) else node.note
        return keypath, note


def _build(ctx: _Ctx, node: _Node, cls: type, kwargs: dict[str, Any]) -> Any:
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        keypath, note = node.locate(exc.path)
        raise ctx.error(f"{keypath}{note}{exc.detail}") from None
    except ValueError as exc:  # not expected: every check raises ConfigError
        raise ctx.error(f"{node.prefix or 'scenario'}: {exc}") from None


def _merge(
    prefix: str,
    given: Mapping[str, Any] | None,
    base: Mapping[str, Any] | None,
    base_note: str,
    lists: dict[str, str],
) -> tuple[dict[str, Any], _Node, dict[str, list[_Node]]]:
    """Merge a file table over a base table.

    Args:
        prefix: Key path of the table (``""`` for the top level).
        given: The table as written in the file.
        base: The base scenario's table (``None`` without a base).
        base_note: Note for inherited values, e.g. ``" (from base 'parking')"``.
        lists: Array keys and their appending key, e.g. ``{"rects": "add_rects"}``.

    Returns:
        The merged values (add keys folded in), the table's node and, per array key, one node
        per element.
    """
    given = dict(given or {})
    base = dict(base or {})
    values: dict[str, Any] = {}
    node = _Node(prefix=prefix)
    add_keys = set(lists.values())
    for k, v in base.items():
        values[k] = v
        node.key_notes[k] = base_note
    for k, v in given.items():
        if k not in add_keys:
            values[k] = v
            node.key_notes[k] = ""
    elements: dict[str, list[_Node]] = {}
    for key, add_key in lists.items():
        note = node.key_notes.get(key, "")
        items = list(values.get(key) or [])
        elems = [_Node(prefix=_join(_join(prefix, key), i), note=note) for i in range(len(items))]
        if add_key in given:
            extra = given[add_key]
            items += extra
            elems += [_Node(prefix=_join(_join(prefix, add_key), j)) for j in range(len(extra))]
            node.key_notes.setdefault(key, "")
        if key in values or add_key in given:
            values[key] = items
        elements[key] = elems
        node.children[key] = elems
    return values, node, elements


def _element_node(elem: _Node, table: Mapping[str, Any]) -> _Node:
    """Key notes of an array-of-tables element: given keys inherit the element's note."""
    elem.key_notes = {k: elem.note for k in table}
    return elem


def scenario_from_dict(
    d: Mapping[str, Any],
    *,
    source: str = "<dict>",
    base_dir: str | os.PathLike | None = None,
    warn_ignored: bool = False,
) -> Scenario:
    """Build and validate a :class:`~jaxmtt.config.Scenario` from a TOML-shaped dictionary.

    ``None`` values of optional keys (``d0``, ``n_targets``, ``replay_file``, ``birth_cov``)
    mean "not set", so ``Scenario.to_dict(resolved=False)``
    reads back to an equal scenario.

    Args:
        d: The dictionary (as parsed from TOML).
        source: How error messages name the source (a file name).
        base_dir: Folder against which a relative ``truth.replay_file`` is resolved (the
            scenario file's folder); ``None`` leaves it relative to the working directory.
        warn_ignored: Warn (:class:`~jaxmtt.config.ScenarioWarning`) about keys the dictionary
            writes that the scenario's choices ignore (:func:`ignored_settings`); on for files.

    Returns:
        The validated scenario.

    Raises:
        ScenarioError: On any problem, naming the key path, the value and what is allowed.
    """
    ctx = _Ctx(source)
    if not isinstance(d, Mapping):
        raise ctx.error(f"expected a table of scenario keys, got {_toml_type(d)}")
    data = _TOP.check(d, "", ctx)

    base_d: dict[str, Any] = {}
    base_note = ""
    if "base" in data:
        name = data["base"]
        if name not in list_builtins():
            raise ctx.error(
                f"base = {show_value(name)} is not a built-in scenario; built-ins: "
                f"{', '.join(list_builtins())}"
            )
        base_d = builtin(name).to_dict(resolved=False)
        base_note = f" (from base '{name}')"

    top, root, top_elems = _merge("", data, base_d, base_note, {"agents": "add_agents"})
    if "name" not in top:
        raise ctx.error("name is required but missing at the top level: expected a string")

    # [map] and [map.forest]
    map_given, map_base = data.get("map") or {}, base_d.get("map") or {}
    map_vals, map_node, _ = _merge(
        "map",
        map_given,
        map_base,
        base_note,
        {"rects": "add_rects", "polygons": "add_polygons", "circles": "add_circles"},
    )
    root.children["map"] = map_node
    if map_vals.get("forest") is not None:
        forest_vals, forest_node, _ = _merge(
            "map.forest", map_given.get("forest"), map_base.get("forest"), base_note, {}
        )
        map_node.children["forest"] = forest_node
        map_vals["forest"] = _build(ctx, forest_node, ForestConfig, forest_vals)
    map_cfg = _build(ctx, map_node, MapConfig, map_vals)

    # [[agents]]
    agents = []
    for elem, a in zip(top_elems["agents"], top.get("agents", []), strict=True):
        node = _element_node(elem, a)
        sensor_kw = {k: a[k] for k in ("fov", "alpha", "r0") if k in a}
        sensor = _build(ctx, node, SensorConfig, sensor_kw)
        agent_kw = {k: a[k] for k in ("start", "v_max", "v0", "d0") if k in a}
        agents.append(_build(ctx, node, AgentConfig, {**agent_kw, "sensor": sensor}))

    # [truth] and [[truth.routes]]
    truth_vals, truth_node, elems = _merge(
        "truth", data.get("truth"), base_d.get("truth"), base_note, {"routes": "add_routes"}
    )
    root.children["truth"] = truth_node
    routes = []
    for elem, r in zip(elems["routes"], truth_vals.get("routes", []), strict=True):
        routes.append(_build(ctx, _element_node(elem, r), RouteConfig, dict(r)))
    if "routes" in truth_vals:
        truth_vals["routes"] = tuple(routes)
    rf = truth_vals.get("replay_file")
    kind = truth_vals.get("kind", "route")
    if rf is not None and kind in ("route", "levy"):
        note = truth_node.key_notes.get("replay_file", "")
        raise ctx.error(
            f"truth.replay_file{note} = {show_value(rf)} is only read by truth.kind = "
            f'"replay" (kind is {show_value(kind)}, which would ignore it): set kind = "replay" '
            "or remove replay_file"
        )
    if rf is not None and base_dir is not None and not os.path.isabs(rf):
        if truth_node.key_notes.get("replay_file") == "":
            truth_vals["replay_file"] = os.path.normpath(os.path.join(os.fspath(base_dir), rf))
    digest = truth_vals.pop("replay_sha256", None)
    truth = _build(ctx, truth_node, TruthConfig, truth_vals)
    if digest is not None:
        if truth.kind != "replay":
            raise ctx.error(
                f"truth.replay_sha256 = {show_value(digest)}: only allowed with "
                'truth.kind = "replay"'
            )
        actual = truth.replay_data().sha256
        if digest.lower() != actual:
            raise ctx.error(
                f"truth.replay_sha256 = {show_value(digest)} does not match the content of "
                f"{truth.replay_file!r} (SHA-256 {actual}): the file has changed"
            )

    # flat sections
    sections = {}
    for key, cls in _SECTIONS.items():
        vals, node, _ = _merge(key, data.get(key), base_d.get(key), base_note, {})
        root.children[key] = node
        sections[key] = _build(ctx, node, cls, vals)

    kw: dict[str, Any] = {"name": top["name"]}
    if "target_sigma_a" in top:
        kw["target_sigma_a"] = top["target_sigma_a"]
    scenario = _build(
        ctx,
        root,
        Scenario,
        {**kw, "map": map_cfg, "agents": tuple(agents), "truth": truth, **sections},
    )
    if warn_ignored:
        for msg in ignored_settings(scenario, data):
            warnings.warn(ScenarioWarning(f"{source}: {msg}"), stacklevel=2)
    return scenario


#: Per ``truth.kind``, the ``[truth]`` keys that kind does not read (``replay_file`` outside
#: ``"replay"`` is an error instead, raised by :class:`~jaxmtt.config.TruthConfig`).
_TRUTH_IGNORES = {
    "route": (),
    "levy": ("bend",),
    "replay": (
        "speed_range",
        "levy_exponent",
        "levy_min_step",
        "levy_max_step",
        "bend",
        "truth_seed",
        "per_trial",
        "routes",
        "add_routes",
    ),
}


def ignored_settings(scenario: Scenario, written: Mapping[str, Any]) -> list[str]:
    """Settings a file writes that the scenario's choices make ineffective (for warnings).

    Only keys the file itself writes with a value other than the default count (a base's
    values, defaults and a complete file from ``jaxmtt scenario show`` stay quiet):

    * ``[truth]``: ``bend`` with ``kind = "levy"`` (free flights have uniform headings);
      ``routes``/``add_routes`` with ``kind = "levy"`` when ``n_targets`` is also given (the
      routes only count targets); with ``kind = "replay"`` everything but ``kind``,
      ``n_targets``, ``replay_file`` and ``replay_sha256``;
    * ``[tracker]``: ``lbp_iterations`` with ``association = "exact"``;
    * ``[consensus]``: the communication faults (``p_loss``, ``dropout``,
      ``max_tracks_per_message``) with ``iterations = 0`` (no messages to lose);
    * and the valid but probably unintended settings of
      :func:`jaxmtt.config.scenario_checks.suspicious_settings` (an unused ``truth_seed``,
      ``belief_tracks`` below the number of targets, no UAV able to reach any target).

    Args:
        scenario: The loaded scenario.
        written: The file's (checked) table, as parsed.

    Returns:
        One message per rule that applies, naming the keys and saying why.
    """
    defaults = {f.name: f.default for f in dataclasses.fields(TruthConfig)}
    kind = scenario.truth.kind
    truth = written.get("truth") or {}

    def changed(key: str) -> bool:
        if key not in truth:
            return False
        if key in ("routes", "add_routes"):
            return bool(truth[key])
        value = truth[key]
        default = defaults[key]
        if isinstance(default, tuple):
            return [float(v) for v in value] != list(default)
        return value != default

    out = []
    keys = [k for k in _TRUTH_IGNORES.get(kind, ()) if changed(k)]
    if kind == "levy" and truth.get("n_targets") is not None:
        keys += [k for k in ("routes", "add_routes") if changed(k)]
    if keys:
        names = ", ".join(f"truth.{k}" for k in keys)
        verb = "is" if len(keys) == 1 else "are"
        why = {
            "levy": "free Levy flights have uniform headings and, with n_targets given, routes "
            "only count targets",
            "replay": "replayed positions come from replay_file alone",
        }[kind]
        out.append(
            f'{names} {verb} ignored with truth.kind = "{kind}" ({why}); remove '
            f"{'it' if len(keys) == 1 else 'them'}, or choose the kind that reads "
            f"{'it' if len(keys) == 1 else 'them'} (docs/scenario.md, Truth kinds)"
        )
    tracker = written.get("tracker") or {}
    default_lbp = TrackerConfig.__dataclass_fields__["lbp_iterations"].default
    if (
        tracker.get("lbp_iterations", default_lbp) != default_lbp
        and scenario.tracker.association != "lbp"
    ):
        out.append(
            "tracker.lbp_iterations is ignored with tracker.association = "
            f'"{scenario.tracker.association}" (it is read by "lbp" only); remove it, or set '
            'association = "lbp"'
        )
    cons = written.get("consensus") or {}
    faults = [
        k
        for k, default in COMMS_FAULT_DEFAULTS.items()
        if k in cons and getattr(scenario.consensus, k) != default
    ]
    if faults and scenario.consensus.iterations == 0:
        names = ", ".join(f"consensus.{k}" for k in faults)
        out.append(
            f"{names} {'is' if len(faults) == 1 else 'are'} ignored with consensus.iterations = "
            "0 (no consensus, so no messages to lose or limit); remove "
            f"{'it' if len(faults) == 1 else 'them'}, or set iterations >= 1"
        )
    from jaxmtt.config.scenario_checks import suspicious_settings

    return out + suspicious_settings(scenario, written)


def read_scenario_file(path: str | os.PathLike) -> Scenario:
    """Load a TOML scenario file (see ``docs/scenario.md``).

    Raises:
        ScenarioError: If the file cannot be read, is not valid TOML (the message gives the
            line and column) or does not describe a valid scenario.
    """
    name = os.fspath(path)
    try:
        with open(name, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{name}: invalid TOML: {_toml_message(name, exc)}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise ScenarioError(f"{name}: cannot read the file: {exc.strerror or exc}") from None
    return scenario_from_dict(
        data,
        source=name,
        base_dir=os.path.dirname(os.path.abspath(name)),
        warn_ignored=True,
    )


_AT_LINE = re.compile(r"\(at line (\d+), column (\d+)\)")


def _toml_message(name: str, exc: tomllib.TOMLDecodeError) -> str:
    """``tomllib``'s message, with the key named when a key or table is defined twice.

    ``tomllib`` says "Cannot overwrite a value" or "Cannot declare ('sim',) twice" without the
    key; this reads the offending line and names it (TOML allows each key once per table).
    """
    text = str(exc)
    m = _AT_LINE.search(text)
    if not m or not ("overwrite" in text or "twice" in text or "mutate" in text):
        return text
    try:
        with open(name, encoding="utf-8", errors="replace") as fh:
            lines = fh.read().splitlines()
        line = lines[int(m.group(1)) - 1]
    except (OSError, IndexError):
        return text
    head = line.split("#", 1)[0].strip()
    if head.startswith("["):
        table = head.strip("[] \t")
        what = (
            f"table [{table}] is defined twice"
            if not head.startswith("[[")
            else (f"[[{table}]] conflicts with an earlier table or key of that name")
        )
    elif "=" in head:
        key = head.split("=", 1)[0].strip()
        what = f"key '{key}' is defined twice in its table"
    else:
        return text
    return (
        f"{what} (at line {m.group(1)}, column {m.group(2)}); each key may be written once per "
        "table: remove or merge the repeated one"
    )


def load_scenario(path_or_name: str | os.PathLike) -> Scenario:
    """A scenario from a TOML file or a built-in name.

    An existing file wins over a built-in of the same name.

    Raises:
        ScenarioError: If it is neither, or the file is invalid.
    """
    p = os.fspath(path_or_name)
    if os.path.isfile(p):
        return read_scenario_file(p)
    if p in list_builtins():
        return builtin(p)
    if os.path.exists(p):
        raise ScenarioError(f"{p}: not a file")
    if p.endswith(".toml") or os.sep in p or "/" in p:
        raise ScenarioError(f"{p}: no such file")
    raise ScenarioError(
        f"{p!r} is neither a scenario file nor a built-in scenario; built-ins: "
        f"{', '.join(list_builtins())}"
    )


# ---------------------------------------------------------------------------------------------
# Writing TOML
# ---------------------------------------------------------------------------------------------


def _toml_str(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _tv(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write a non-finite float {v!r}")
        return repr(v)
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_tv(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def _kv(k: str, v: Any, multiline: bool = False) -> list[str]:
    if multiline and isinstance(v, list) and v:
        return [f"{k} = ["] + [f"    {_tv(x)}," for x in v] + ["]"]
    return [f"{k} = {_tv(v)}"]


def scenario_to_toml(
    scenario: Scenario, *, header: str | None = None, annotate: bool = False
) -> str:
    """Write a scenario as a complete TOML file that :func:`load_scenario` reads back equal.

    Every field is written (keys whose value is unset, ``None``, are left out).

    Args:
        scenario: The scenario.
        header: Comment lines to put first.
        annotate: Add comments with resolved values (base radius when ``d0`` is unset, the
            number of targets).
    """
    d = scenario.to_dict(resolved=False)
    lines: list[str] = []
    if header:
        lines += [f"# {h}".rstrip() for h in header.splitlines()]
        lines.append("")
    lines += _kv("name", d["name"]) + _kv("target_sigma_a", d["target_sigma_a"])
    lines += ["", "[map]"]
    for k, v in d["map"].items():
        if k != "forest":
            lines += _kv(k, v, multiline=k in ("rects", "polygons", "circles"))
    forest = scenario.map.forest
    if forest is not None:
        lines += ["", "[map.forest]"]
        for k, v in d["map"]["forest"].items():
            if v is not None:
                lines += _kv(k, v)
        if annotate:
            (x0, x1), (y0, y1) = forest.canvas(scenario.map)
            mean = forest.expected_count(scenario.map)
            lines.append(
                f"# canvas [{x0!r}, {x1!r}] x [{y0!r}, {y1!r}]: {mean:.6g} circles per map on "
                f"average, {forest.capacity} slots"
            )
    for a, agent in zip(d["agents"], scenario.agents, strict=True):
        lines += ["", "[[agents]]"]
        for k, v in a.items():
            if v is not None:
                lines += _kv(k, v)
        if annotate and a["d0"] is None:
            lines.append(f"# d0 unset: base-policy radius = FoV diagonal = {agent.base_radius!r}")
    lines += ["", "[truth]"]
    routes = d["truth"]["routes"]
    for k, v in d["truth"].items():
        if k != "routes" and v is not None:
            lines += _kv(k, v)
    if not routes:
        lines.append("routes = []")
    if annotate:
        lines.append(f"# number of targets: {scenario.num_targets}")
    for r in routes:
        lines += ["", "[[truth.routes]]"]
        for k, v in r.items():
            lines += _kv(k, v)
    for sec in _SECTIONS:
        lines += ["", f"[{sec}]"]
        for k, v in d[sec].items():
            if v is not None:
                lines += _kv(k, v, multiline=k in ("birth_cov", "dropout"))
    return "\n".join(lines) + "\n"
