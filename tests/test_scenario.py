"""Scenario configuration: dataclasses, built-ins, TOML loading, errors and the CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmtt.cli import main
from jaxmtt.config import (
    AgentConfig,
    ConfigError,
    ConsensusConfig,
    ForestConfig,
    MapConfig,
    PlannerConfig,
    RouteConfig,
    Scenario,
    ScenarioError,
    SensorConfig,
    SimConfig,
    TrackerConfig,
    TruthConfig,
    read_replay_data,
)
from jaxmtt.config.builtin_scenarios import builtin, builtin_description, list_builtins
from jaxmtt.config.toml_io import (
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
    schema_keys,
)
from jaxmtt.world.occlusion import map_occlusion

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _run(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args],
        cwd=ROOT,
        env=env or _env(),
        capture_output=True,
        text=True,
        timeout=60,
    )


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


# ---------------------------------------------------------------------------------------------
# Built-ins
# ---------------------------------------------------------------------------------------------


def test_list_builtins():
    assert list_builtins() == (
        "parking",
        "parking-authors",
        "forest",
        *(f"forest-r{r}-l{lam}" for r in (1, 5) for lam in (0.001, 0.003, 0.005)),
        "swarm",
    )
    for n in list_builtins():
        assert builtin_description(n)
    with pytest.raises(ScenarioError, match="unknown built-in scenario 'garage'"):
        builtin("garage")


def test_swarm_is_24_by_64_on_an_incomplete_graph(tmp_path, capsys):
    import numpy as np
    from scipy.stats import poisson

    s = builtin("swarm")
    assert (s.n_agents, s.num_targets) == (24, 64)
    assert s.truth.kind == "levy" and s.truth.per_trial
    assert s.tracker.association == "lbp" and s.tracker.max_tracks >= s.num_targets
    assert s.tracker.meas_overflow == "drop" and s.tracker.max_meas < s.num_targets  # packed
    assert s.consensus.weights == "metropolis" and s.consensus.max_neighbours == 6
    assert (s.planner.belief_tracks, s.planner.belief_select) == (8, "near")
    assert s.planner.local_agents == 4
    pos = np.array([a.start for a in s.agents])
    (xa, xb), (ya, yb) = s.map.x_range, s.map.y_range
    assert np.all((pos > [xa, ya]) & (pos < [xb, yb]))
    d = np.sqrt(((pos[:, None] - pos[None]) ** 2).sum(-1))
    degree = ((d <= s.consensus.comm_range).sum(1) - 1).tolist()
    assert min(degree) == 2 and max(degree) == 4  # grid neighbours only: not complete
    # connected: the paper's consensus can still spread information over the whole fleet
    reach = np.eye(24, dtype=bool) | (d <= s.consensus.comm_range)
    for _ in range(24):
        reach = (reach.astype(int) @ reach.astype(int)) > 0
    assert reach.all()
    # the three cameras of parking, cycled; a forest that overflows its slots in < 1e-6 of maps
    assert {a.sensor.fov for a in s.agents} == {20.0, 25.0, 22.0}
    f = s.map.forest
    assert poisson.sf(f.capacity, f.density * (xb - xa) * (yb - ya)) < 1e-6
    # its file passes the strict check: a local belief (belief_select = "near") is by design
    assert main(["scenario", "check", str(_write(tmp_path, scenario_to_toml(s))), "--strict"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_parking_has_the_papers_numbers():
    s = builtin("parking")
    assert s.name == "parking"
    assert s.map.x_range == (-40.0, 100.0) and s.map.y_range == (-20.0, 80.0)
    assert s.map.rects == (
        (10.0, 65.0, 37.0, 42.0),
        (10.0, 65.0, 17.0, 23.0),
        (76.0, 93.0, 37.0, 42.0),
        (76.0, 100.0, 0.0, 23.0),
    )
    assert s.map.polygons == ()
    assert [a.start for a in s.agents] == [(25.0, 10.0), (20.0, 31.0), (10.0, 50.0)]
    assert [a.sensor.fov for a in s.agents] == [20.0, 25.0, 22.0]
    assert [a.sensor.alpha for a in s.agents] == [0.1, 0.15, 0.12]
    for a in s.agents:
        assert a.sensor.r0 == 2.0 and a.v0 == 5.0 and a.v_max == 5.0 and a.d0 is None
        assert a.base_radius == pytest.approx(a.sensor.fov * math.sqrt(2))
    assert s.consensus.comm_range == 200.0 and s.consensus.iterations == 5
    assert s.truth.kind == "route" and s.num_targets == 4
    # the authors' trajectories (start, end and nine waypoints 4 s apart, docs/scenario.md)
    assert [(r.start, r.end) for r in s.truth.routes] == [
        ((27.0, 1.0), (50.7, 66.1)),
        ((42.0, 7.2), (-23.9, -11.5)),
        ((23.0, 32.0), (90.8, 51.0)),
        ((10.0, 55.7), (76.0, 35.4)),
    ]
    assert [len(r.waypoints) for r in s.truth.routes] == [9, 9, 9, 9]
    assert s.truth.routes[0].waypoints[2] == (31.4, 22.8)  # target 1 at the bottom vegetation
    assert s.truth.speed_range == (1.0, 3.0)
    assert s.sim.p_d == 0.9 and s.tracker.p_d == 0.9
    assert s.sim.noise_scale == 1.0 and s.sim.clutter_rate == 0.0
    assert s.sim.dt == 0.2 and s.sim.steps_per_epoch == 5 and s.sim.epochs == 40
    assert s.sim.period == pytest.approx(1.0)
    assert s.target_sigma_a == 1.0
    tr = s.tracker
    assert (tr.confirm_m, tr.confirm_n, tr.delete_m, tr.delete_n) == (2, 3, 5, 5)
    assert s.planner.horizon == 5 and s.planner.samples == 50


def test_parking_authors_differs_only_where_stated():
    p, a = builtin("parking"), builtin("parking-authors")
    assert a.name == "parking-authors"
    assert [x.sensor.alpha for x in a.agents] == [0.3, 0.3, 0.24]
    assert [x.d0 for x in a.agents] == [40.0, 40.0, 40.0]
    assert [x.base_radius for x in a.agents] == [40.0, 40.0, 40.0]
    assert a.sim.noise_scale == 0.5 and a.sim.p_d == 1.0
    assert a.tracker.p_d == 0.9
    assert a.tracker.confirmed_deletion == "never" and a.tracker.max_pos_cov_trace == 1e9
    assert a.tracker.priority_gating is False
    pa = a.planner
    assert (pa.reward, pa.terminal, pa.mwtp_gamma) == ("pos_cov_trace", "mwtp", 0.5)
    assert (pa.rollout_alpha, pa.rollout_fusion, pa.search) == ("cancel", "central", "none")
    for x, y in zip(a.agents, p.agents, strict=True):
        assert (x.start, x.sensor.fov, x.sensor.r0, x.v0, x.v_max) == (
            y.start,
            y.sensor.fov,
            y.sensor.r0,
            y.v0,
            y.v_max,
        )
    same = dataclasses.replace(
        a,
        name="parking",
        agents=p.agents,
        sim=dataclasses.replace(a.sim, noise_scale=1.0, p_d=0.9),
        tracker=p.tracker,
        planner=p.planner,
    )
    assert same == p


def test_builtins_are_hashable_frozen_and_plain():
    s = builtin("parking")
    assert hash(s) == hash(builtin("parking")) and {s: 1}[builtin("parking")] == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "x"  # type: ignore[misc]
    json.dumps(s.to_dict())  # JSON-ready
    occ = map_occlusion(s.map)
    assert occ.rects.shape == (4, 4) and occ.polys.shape[0] == 0


# ---------------------------------------------------------------------------------------------
# Dataclasses
# ---------------------------------------------------------------------------------------------


def test_dataclasses_coerce_to_tuples_and_floats():
    a = AgentConfig(start=[1, 2], sensor=SensorConfig(fov=20, alpha=1, r0=2))
    assert a.start == (1.0, 2.0) and isinstance(a.start, tuple)
    assert isinstance(a.start[0], float) and isinstance(a.sensor.fov, float)
    m = MapConfig(rects=[[0, 1, 0, 1]], polygons=[[[0, 0], [1, 0], [0, 1]]])
    assert m.rects == ((0.0, 1.0, 0.0, 1.0),) and isinstance(m.polygons[0][0], tuple)
    t = TrackerConfig(birth_cov=[[1 if i == j else 0 for j in range(4)] for i in range(4)])
    assert isinstance(t.birth_cov, tuple) and hash(t)
    assert AgentConfig((0, 0), d0=10).base_radius == 10.0


@pytest.mark.parametrize(
    "make, field, text",
    [
        (lambda: SensorConfig(fov=0), ("fov",), "sensor.fov = 0 is out of range"),
        (lambda: AgentConfig((0, 0), v0=6.0), ("v0",), "agent.v0 = 6.0 exceeds v_max = 5.0"),
        (lambda: AgentConfig((0, "a")), ("start", 1), 'agent.start[1] must be a number, got "a"'),
        (lambda: MapConfig(x_range=(5, 5)), ("x_range",), "need low < high"),
        (lambda: MapConfig(polygons=[[[0, 0], [1, 1], [2, 2]]]), ("polygons", 0), "zero area"),
        (lambda: RouteConfig((0, 0), (0, 0)), ("end",), "repeats the previous point"),
        (lambda: TruthConfig(kind="levy"), ("n_targets",), "required for truth.kind"),
        (
            lambda: TruthConfig(levy_exponent=3.0, n_targets=1, kind="levy"),
            ("levy_exponent",),
            "(0.0, 3.0)",
        ),
        (
            lambda: TruthConfig(routes=(RouteConfig((0, 0), (1, 1)),), per_trial=1),
            ("per_trial",),
            "boolean",
        ),
        (lambda: SimConfig(clutter_rate=-1e-3), ("clutter_rate",), "sim.clutter_rate"),
        (lambda: ConsensusConfig(iterations=-1), ("iterations",), "[0, 1000]"),
        (lambda: PlannerConfig(strategy="best2bin"), ("strategy",), '"rand1bin", "best1bin"'),
        (
            lambda: PlannerConfig(all_at_once_population_per_dim=1),
            ("all_at_once_population_per_dim",),
            "[2, 100000]",
        ),
        (
            lambda: PlannerConfig(base_policy_sign="away"),
            ("base_policy_sign",),
            '"toward", "paper"',
        ),
    ],
)
def test_dataclass_errors_name_field_and_range(make, field, text):
    with pytest.raises(ConfigError) as info:
        make()
    assert info.value.path == field
    assert text in str(info.value)
    assert isinstance(info.value, ValueError)


def test_scenario_cross_field_checks():
    p = builtin("parking")
    with pytest.raises(ConfigError, match=r"agents\[2\]\.start = \[10\.0, 50\.0\] is outside"):
        dataclasses.replace(p, map=dataclasses.replace(p.map, y_range=(-20.0, 45.0)))
    with pytest.raises(ConfigError, match=r"tracker\.max_tracks = 3 is too small"):
        dataclasses.replace(p, tracker=dataclasses.replace(p.tracker, max_tracks=3))
    # clutter needs room in the scan: 4 targets + budget for lam = 0.01 * 25^2 = 6.25
    with pytest.raises(ConfigError, match=r"tracker\.max_meas = 6 is too small.*clutter"):
        dataclasses.replace(p, sim=dataclasses.replace(p.sim, clutter_rate=0.01))
    with pytest.raises(ConfigError, match="agents is empty"):
        dataclasses.replace(p, agents=())
    with pytest.raises(ConfigError, match="name"):
        dataclasses.replace(p, name="has space")


# ---------------------------------------------------------------------------------------------
# Round trips and hashes
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["parking", "parking-authors", "forest"])
def test_show_round_trip(name, tmp_path, capsys):
    assert main(["scenario", "show", name]) == 0
    text = capsys.readouterr().out
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    loaded = load_scenario(f)
    assert loaded == builtin(name)
    assert loaded.config_hash() == builtin(name).config_hash()
    # show of a file (base merged in) is again the same scenario
    assert main(["scenario", "show", str(f)]) == 0
    f2 = tmp_path / "again.toml"
    f2.write_text(capsys.readouterr().out)
    assert load_scenario(f2) == builtin(name)


def _rich_scenario(tmp_path: Path | None = None) -> Scenario:
    p = builtin("parking")
    truth = TruthConfig(
        kind="levy",
        n_targets=6,
        routes=(RouteConfig((0, 0), (10, 10), ((5, 1), (7, 3))),),
        speed_range=(0.5, 0.5),
        levy_exponent=1.2,
        bend=0.0,
        truth_seed=12345,
        per_trial=True,
    )
    return dataclasses.replace(
        p,
        name="rich_1.0",
        map=MapConfig(
            x_range=(-1e3, 1e3),
            y_range=(0.1, 1e-1 + 3),
            rects=((0.0, 0.0, 1.0, 2.0),),
            polygons=(((0, 1), (2, 1), (2, 3), (1, 3.5)), ((0, 0.5), (1, 0.5), (0.5, 3))),
        ),
        agents=(AgentConfig((1e-7, 2.5), SensorConfig(fov=1e-3, alpha=1e5, r0=1 / 3), d0=7.0),),
        truth=dataclasses.replace(
            truth, routes=(RouteConfig((0, 0.5), (10, 2), ((5, 1), (7, 3))),)
        ),
        tracker=TrackerConfig(
            association="lbp",
            max_meas=100,
            birth_cov=((2.0, 0.5, 0, 0), (0.5, 2.0, 0, 0), (0, 0, 1.0, 0), (0, 0, 0, 1.0)),
        ),
        sim=SimConfig(clutter_rate=1e-4, epochs=3),
        consensus=ConsensusConfig(weights="metropolis", iterations=0, comm_range=0.0),
        planner=PlannerConfig(
            all_at_once_population_per_dim=12, strategy="best1bin", base_policy_sign="paper"
        ),
        target_sigma_a=0.25,
    )


def test_toml_round_trip_of_every_feature(tmp_path):
    s = _rich_scenario()
    f = tmp_path / "rich.toml"
    f.write_text(scenario_to_toml(s, header="rich\nscenario", annotate=True))
    assert load_scenario(f) == s
    assert scenario_from_dict(s.to_dict(resolved=False)) == s
    # the resolved dictionary describes the same configuration
    assert scenario_from_dict(s.to_dict()).config_hash() == s.config_hash()


@settings(max_examples=40, deadline=None)
@given(
    fov=st.floats(1e-6, 1e6),
    alpha=st.floats(1e-9, 1e6),
    lo=st.floats(1e-6, 1e3),
    extra=st.floats(0, 1e3),
    seed=st.integers(0, 2**31 - 1),
)
def test_toml_round_trip_floats(fov, alpha, lo, extra, seed):
    import tomllib

    p = builtin("parking")
    s = dataclasses.replace(
        p,
        agents=(AgentConfig((0.0, 0.0), SensorConfig(fov=fov, alpha=alpha)),),
        truth=dataclasses.replace(p.truth, speed_range=(lo, lo + extra), truth_seed=seed),
    )
    back = scenario_from_dict(tomllib.loads(scenario_to_toml(s)))
    assert back == s and back.config_hash() == s.config_hash()


_HASH_SNIPPET = (
    "import sys; from jaxmtt.config.toml_io import load_scenario; "
    "print(load_scenario(sys.argv[1]).config_hash())"
)


def test_hash_is_stable_across_processes(tmp_path):
    f = tmp_path / "rich.toml"
    f.write_text(scenario_to_toml(_rich_scenario()))
    for src in ("parking", str(f)):
        env = _env()
        env["PYTHONHASHSEED"] = "12345"
        out = _run("-c", _HASH_SNIPPET, src, env=env)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == load_scenario(src).config_hash()
        assert re.fullmatch(r"[0-9a-f]{64}", out.stdout.strip())


def test_hash_changes_with_any_value_and_not_with_spelling():
    p = builtin("parking")
    h = p.config_hash()
    changed = [
        dataclasses.replace(p, sim=dataclasses.replace(p.sim, p_d=0.91)),
        dataclasses.replace(p, name="parking2"),
        dataclasses.replace(p, target_sigma_a=1.0000001),
        dataclasses.replace(p, planner=dataclasses.replace(p.planner, samples=51)),
        dataclasses.replace(p, agents=p.agents[::-1]),
        dataclasses.replace(p, map=dataclasses.replace(p.map, rects=p.map.rects[:3])),
    ]
    hashes = {c.config_hash() for c in changed}
    assert h not in hashes and len(hashes) == len(changed)
    # the same values spelled differently: ints for floats, d0 given as the FoV diagonal
    d = p.to_dict(resolved=False)
    d["agents"][0]["fov"] = 20
    d["agents"][0]["d0"] = 20 * math.sqrt(2)
    d["sim"]["epochs"] = 40
    d["target_sigma_a"] = 1
    assert scenario_from_dict(d).config_hash() == h


# ---------------------------------------------------------------------------------------------
# base and add_*
# ---------------------------------------------------------------------------------------------


def test_base_overrides_merge_key_by_key(tmp_path):
    f = _write(
        tmp_path,
        """
        name = "parking-long"
        base = "parking"
        target_sigma_a = 0.5
        [sim]
        epochs = 10
        [tracker]
        p_d = 0.8
        [truth]
        speed_range = [1, 2]
        """,
    )
    s = load_scenario(f)
    p = builtin("parking")
    expect = dataclasses.replace(
        p,
        name="parking-long",
        target_sigma_a=0.5,
        sim=dataclasses.replace(p.sim, epochs=10),
        tracker=dataclasses.replace(p.tracker, p_d=0.8),
        truth=dataclasses.replace(p.truth, speed_range=(1.0, 2.0)),
    )
    assert s == expect
    # without a name the base's name is kept
    g = _write(tmp_path, 'base = "parking-authors"\n', "g.toml")
    assert load_scenario(g) == builtin("parking-authors")


def test_add_arrays_append_and_arrays_replace(tmp_path):
    f = _write(
        tmp_path,
        """
        name = "more"
        base = "parking"
        [[add_agents]]
        start = [80, 60]
        fov = 30
        [map]
        add_rects = [[0, 1, 0, 1]]
        add_polygons = [[[40, 50], [50, 50], [45, 58]]]
        [[truth.add_routes]]
        start = [-30, 70]
        end = [60, 75]
        waypoints = [[0, 60]]
        """,
    )
    s = load_scenario(f)
    p = builtin("parking")
    assert s.agents[:3] == p.agents and s.agents[3] == AgentConfig((80, 60), SensorConfig(fov=30))
    assert s.map.rects == (*p.map.rects, (0.0, 1.0, 0.0, 1.0))
    assert s.map.polygons == (((40.0, 50.0), (50.0, 50.0), (45.0, 58.0)),)
    assert s.truth.routes[:4] == p.truth.routes
    assert s.truth.routes[4] == RouteConfig((-30, 70), (60, 75), ((0, 60),))
    assert s.num_targets == 5

    g = _write(
        tmp_path,
        """
        name = "fewer"
        base = "parking"
        [[agents]]
        start = [0, 0]
        [[add_agents]]
        start = [1, 1]
        [map]
        rects = []
        [[truth.routes]]
        start = [0, 0]
        end = [1, 1]
        """,
        "g.toml",
    )
    s = load_scenario(g)
    assert [a.start for a in s.agents] == [(0.0, 0.0), (1.0, 1.0)]
    assert s.agents[0].sensor == SensorConfig() and s.agents[0].d0 is None
    assert s.map.rects == () and s.num_targets == 1


def test_replay_truth(tmp_path):
    sub = tmp_path / "data"
    sub.mkdir()
    (sub / "truth.csv").write_text(
        "x,y,t,target,note\n1,2,0,0,a\n3,4,0,7,\n1.5,2,0.2,0,\n3,5,1,7,\n"
    )
    f = _write(
        sub,
        """
        name = "replayed"
        base = "parking"
        [truth]
        kind = "replay"
        replay_file = "truth.csv"
        """,
    )
    s = load_scenario(f)  # relative to the file's folder, not the working directory
    data = (sub / "truth.csv").read_bytes()
    assert s.num_targets == 2 and os.path.isabs(s.truth.replay_file)
    rep = s.truth.replay_data()
    assert rep.xy.shape == (4, 2) and rep.target.tolist() == [0, 7, 0, 7]
    assert s.to_dict()["truth"]["replay_sha256"] == read_replay_data(sub / "truth.csv").sha256
    # the resolved dictionary reads back (the digest is checked against the file)
    assert scenario_from_dict(s.to_dict()).config_hash() == s.config_hash()
    (sub / "truth.csv").write_text("t,target,x,y\n0,0,1,2\n1,0,1,3\n0,1,0,0\n1,1,0,1\n")
    with pytest.raises(ScenarioError, match="truth.replay_sha256 = .* the file has changed"):
        scenario_from_dict(s.to_dict())
    (sub / "truth.csv").write_bytes(data)
    # the hash follows the content, not the path
    other = tmp_path / "copy.csv"
    other.write_bytes((sub / "truth.csv").read_bytes())
    moved = dataclasses.replace(s, truth=dataclasses.replace(s.truth, replay_file=str(other)))
    assert moved.config_hash() == s.config_hash()
    other.write_text("t,target,x,y\n0,0,1,2\n1,0,1,3\n")
    changed = dataclasses.replace(s, truth=dataclasses.replace(s.truth, replay_file=str(other)))
    assert changed.config_hash() != s.config_hash()
    other.write_text("t,target,x,y\n0,0,1,2\n1,0,1,300\n")
    with pytest.raises(
        ScenarioError, match=r"truth.replay_file = .*data row 2 \(target 0, t = 1.0\) at"
    ):
        load_scenario(_write(tmp_path, scenario_to_toml(moved), "outside.toml"))
    other.write_text("t,target,x,y\n0,0,1,2\n1,0,1,3\n0,1,5,5\n")
    with pytest.raises(ScenarioError, match="target 1 has only 1 row"):
        load_scenario(_write(tmp_path, scenario_to_toml(moved), "single.toml"))
    # round trip through show keeps the (absolute) path
    assert load_scenario(_write(tmp_path, scenario_to_toml(s), "r.toml")) == s


def test_docs_examples_load_and_document_every_key():
    doc = (ROOT / "docs" / "scenario.md").read_text()
    import tomllib

    blocks = re.findall(r"```toml\n(.*?)```", doc, re.S)
    assert len(blocks) >= 2
    first = scenario_from_dict(tomllib.loads(blocks[0]), source="docs")
    assert first.n_agents == 2 and first.num_targets == 2
    for b in blocks[1:]:
        scenario_from_dict(tomllib.loads(b), source="docs")
    for table, keys in schema_keys().items():
        for k in keys:
            assert re.search(rf"\b{k}\b", doc), f"docs/scenario.md does not mention {table}.{k}"


def test_schema_follows_the_dataclasses():
    keys = schema_keys()
    for sec, cls in [
        ("sim", SimConfig),
        ("tracker", TrackerConfig),
        ("consensus", ConsensusConfig),
        ("planner", PlannerConfig),
    ]:
        assert keys[sec] == tuple(f.name for f in dataclasses.fields(cls))
    assert set(keys["truth"]) == {f.name for f in dataclasses.fields(TruthConfig)} | {
        "add_routes",
        "replay_sha256",
    }
    assert set(keys["map"]) == {f.name for f in dataclasses.fields(MapConfig)} | {
        "add_rects",
        "add_polygons",
        "add_circles",
    }
    assert keys["map.forest"] == tuple(f.name for f in dataclasses.fields(ForestConfig))
    agent = {f.name for f in dataclasses.fields(AgentConfig)} - {"sensor"}
    agent |= {f.name for f in dataclasses.fields(SensorConfig)}
    assert set(keys["agents"]) == agent


# ---------------------------------------------------------------------------------------------
# Malformed files: one clear message each, exit status 2, no traceback
# ---------------------------------------------------------------------------------------------

_MINI = """
name = "mini"
[[agents]]
start = [0, 0]
[[truth.routes]]
start = [1, 1]
end = [10, 10]
"""

_BASE = 'name = "b"\nbase = "parking"\n'

MALFORMED = {
    "agent_without_start": (
        'name = "x"\n[[agents]]\nfov = 20\n[[truth.routes]]\nstart = [1, 1]\nend = [2, 2]\n',
        "agents[0].start is required but missing in [[agents]] #1",
    ),
    "string_for_number": (
        _BASE + '[[agents]]\nstart = [0, 0]\nfov = "twenty"\n',
        'agents[0].fov = "twenty": expected a number, got a string',
    ),
    "negative_fov": (
        _BASE + "[[agents]]\nstart = [0, 0]\n[[agents]]\nstart = [1, 1]\nfov = -20\n",
        "agents[1].fov = -20 is out of range: allowed (0.0, 1000000.0]",
    ),
    "empty_agent_list": (_BASE + "agents = []\n", "agents is empty"),
    "unknown_top_level_key": (
        _BASE + "epochs = 3\n",
        "unknown key 'epochs' at the top level (it belongs in [sim])",
    ),
    "unknown_nested_key": (
        _BASE + "[[agents]]\nstart = [0, 0]\n[[agents]]\nstart = [1, 1]\nfovv = 20\n",
        "unknown key 'fovv' in [[agents]] #2 (agents[1]) (did you mean 'fov'?); allowed: start,",
    ),
    "unknown_key_in_table": (_BASE + "[sim]\npd = 0.5\n", "unknown key 'pd' in [sim]"),
    "rect_min_gt_max": (
        _BASE + "[map]\nrects = [[65, 10, 37, 42]]\n",
        "map.rects[0] = [65, 10, 37, 42]: need x_min <= x_max",
    ),
    "polygon_two_vertices": (
        _BASE + "[map]\nadd_polygons = [[[0, 0], [5, 0]]]\n",
        "map.add_polygons[0] = [[0, 0], [5, 0]] has 2 vertices: a polygon needs at least 3",
    ),
    "sim_p_d_zero": (_BASE + "[sim]\np_d = 0\n", "sim.p_d = 0 is out of range: allowed (0.0, 1.0]"),
    "tracker_p_d_above_one": (
        _BASE + "[tracker]\np_d = 1.5\n",
        "tracker.p_d = 1.5 is out of range: allowed (0.0, 1.0]",
    ),
    "dt_not_positive": (
        _BASE + "[sim]\ndt = -0.2\n",
        "sim.dt = -0.2 is out of range: allowed (0.0",
    ),
    "epochs_zero": (_BASE + "[sim]\nepochs = 0\n", "sim.epochs = 0 is out of range: allowed [1,"),
    "unknown_truth_kind": (
        _BASE + '[truth]\nkind = "teleport"\n',
        'truth.kind = "teleport" is not allowed: choose one of "route", "levy", "replay"',
    ),
    "route_point_outside_map": (
        _BASE + "[[truth.add_routes]]\nstart = [0, 0]\nend = [0, 200]\n",
        "truth.add_routes[0].end = [0.0, 200.0] is outside the map",
    ),
    "agent_start_outside_map": (
        _BASE + "[[add_agents]]\nstart = [150, 0]\n",
        "add_agents[0].start = [150.0, 0.0] is outside the map: allowed x in [-40.0, 100.0]",
    ),
    "replay_file_missing": (
        _BASE + '[truth]\nkind = "replay"\nreplay_file = "missing.csv"\n',
        "missing.csv\": file not found",
    ),
    "replay_wrong_columns": (
        _BASE + '[truth]\nkind = "replay"\nreplay_file = "cols.csv"\n',
        "the header has columns time,id,x,y (missing t, target): expected the columns t,target,x,y",
    ),
    "bad_toml_syntax": ('name = "x"\n[sim\ndt = 0.2\n', "invalid TOML: "),
    "unknown_base": ('name = "x"\nbase = "garage"\n', 'base = "garage" is not a built-in scenario'),
    "consensus_weights_unknown": (
        _BASE + '[consensus]\nweights = "average"\n',
        'consensus.weights = "average" is not allowed: choose one of "paper", "metropolis"',
    ),
    "birth_cov_not_square": (
        _BASE + "[tracker]\nbirth_cov = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]]\n",
        "tracker.birth_cov = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]] must be a square 4x4",
    ),
    "bool_for_number": (
        _BASE + "[sim]\nepochs = true\n",
        "sim.epochs = true: expected an integer, got a boolean",
    ),
    "float_for_integer": (
        _BASE + "[planner]\nhorizon = 5.5\n",
        "planner.horizon = 5.5: expected an integer, got a float",
    ),
    "non_list_for_list": (
        _BASE + "[map]\nrects = 5\n",
        "map.rects = 5: expected an array of rectangles",
    ),
    "table_instead_of_array_of_tables": (
        _BASE + "[agents]\nstart = [0, 0]\n",
        "agents = {start = [0, 0]}: expected an array of tables [[agents]], got a table",
    ),
    "max_meas_too_small": (
        _BASE + "[tracker]\nmax_meas = 3\n",
        "tracker.max_meas = 3 is too small: the scenario has 4 targets",
    ),
    "v0_above_v_max": (
        _BASE + "[[agents]]\nstart = [0, 0]\nv_max = 3\n",
        "agents[0].v0 (default) = 5.0 exceeds v_max = 3.0",
    ),
    "confirm_m_above_n": (
        _BASE + "[tracker]\nconfirm_m = 4\n",
        "tracker.confirm_m = 4 exceeds confirm_n = 3: allowed [1, confirm_n]",
    ),
    "name_missing": (_MINI.replace('name = "mini"', ""), "name is required but missing"),
    "route_repeats_point": (
        _MINI.replace("end = [10, 10]", "waypoints = [[1, 1]]\nend = [10, 10]"),
        "truth.routes[0].waypoints[0] = [1.0, 1.0] repeats the previous point",
    ),
    "bowtie_polygon": (
        _BASE + "[map]\nadd_polygons = [[[0, 0], [10, 10], [10, 0], [0, 10]]]\n",
        "map.add_polygons[0] = [[0, 0], [10, 10], [10, 0], [0, 10]] is not a simple polygon: "
        "edge 0 ([0.0, 0.0] -> [10.0, 10.0]) meets edge 2 ([10.0, 0.0] -> [0.0, 10.0]); allowed:",
    ),
    "polygon_spike": (
        _BASE + "[map]\npolygons = [[[0, 0], [10, 0], [5, 0], [5, 5]]]\n",
        "map.polygons[0] = [[0, 0], [10, 0], [5, 0], [5, 5]] is not a simple polygon: edge 0",
    ),
    "replay_file_with_route_kind": (
        _BASE + '[truth]\nreplay_file = "truth.csv"\n',
        'truth.replay_file = "truth.csv" is only read by truth.kind = "replay" (kind is "route"',
    ),
    "dt_overflows": (
        _BASE + "[sim]\ndt = 1e308\n", "sim.dt = 1e+308 is out of range: allowed (0.0, 3600.0]"
    ),
    "steps_times_epochs_overflow": (
        _BASE + "[sim]\nsteps_per_epoch = 10000\nepochs = 1000000\n",
        "sim.epochs = 1000000 times steps_per_epoch = 10000 is 10000000000 sensing steps per "
        "trial: allowed at most 10000000",
    ),
    "control_period_too_long": (
        _BASE + "[sim]\ndt = 3600.0\nsteps_per_epoch = 100\n",
        "sim.dt = 3600.0 times steps_per_epoch = 100 is a control period of 360000.0 s: allowed",
    ),
    "lbp_iterations_beyond_int32": (
        _BASE + "[tracker]\nlbp_iterations = 100000000000\n",
        "tracker.lbp_iterations = 100000000000 is out of range: allowed [1, 10000]",
    ),
    "map_coordinates_too_large": (
        _BASE + "[map]\nx_range = [-1e300, 1e300]\n",
        "map.x_range[0] = -1e+300 is out of range: allowed [-1000000.0, 1000000.0]",
    ),
    "too_many_rollouts": (
        _BASE + "[planner]\npopulation = 100000\nsamples = 1000\n",
        "planner.population = 100000 times samples = 1000 is 100000000 imagined rollouts",
    ),
    "duplicate_key": (
        _BASE + "[sim]\ndt = 0.2\ndt = 0.3\n",
        "invalid TOML: key 'dt' is defined twice in its table (at line 5, column",
    ),
    "duplicate_table": (
        _BASE + "[sim]\ndt = 0.2\n[sim]\nepochs = 3\n",
        "invalid TOML: table [sim] is defined twice (at line 5, column",
    ),
    "tracker_fidelity_central": (
        _BASE + '[planner]\nfidelity = "tracker"\nrollout_fusion = "central"\n',
        "planner.rollout_fusion = 'central' needs fidelity = 'information'",
    ),
    "levy_without_n_targets": (
        _MINI.replace(
            "[[truth.routes]]\nstart = [1, 1]\nend = [10, 10]\n", '[truth]\nkind = "levy"\n'
        ),
        'truth.n_targets (default) is required for truth.kind = "levy"',
    ),
}  # fmt: skip

# These go through a real `python -m jaxmtt.cli` process; the rest through main() in-process.
SUBPROCESS_CASES = ("negative_fov", "unknown_nested_key", "bad_toml_syntax", "replay_file_missing")


def _malformed_file(tmp_path: Path, case: str) -> Path:
    (tmp_path / "cols.csv").write_text("time,id,x,y\n0,0,1,1\n")
    return _write(tmp_path, MALFORMED[case][0], f"{case}.toml")


def test_there_are_at_least_twenty_distinct_malformed_cases():
    assert len(MALFORMED) >= 20
    assert len({m for _, m in MALFORMED.values()}) == len(MALFORMED)


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_file_in_process(case, tmp_path, capsys):
    f = _malformed_file(tmp_path, case)
    assert main(["scenario", "check", str(f)]) == 2
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err.startswith(f"error: {f}: ")
    assert out.err.count("\n") == 1
    assert "Traceback" not in out.err
    assert MALFORMED[case][1] in out.err, out.err
    with pytest.raises(ScenarioError):
        load_scenario(f)


@pytest.mark.parametrize("case", SUBPROCESS_CASES)
def test_malformed_file_subprocess(case, tmp_path):
    f = _malformed_file(tmp_path, case)
    out = _run("-m", "jaxmtt.cli", "scenario", "check", str(f))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert out.stderr.startswith("error: ") and MALFORMED[case][1] in out.stderr, out.stderr


def test_bad_toml_reports_the_line(tmp_path, capsys):
    f = _write(tmp_path, 'name = "x"\n\n[sim]\ndt = = 0.2\n')
    assert main(["scenario", "check", str(f)]) == 2
    assert "(at line 4, column" in capsys.readouterr().err


def test_missing_file_and_unknown_name(tmp_path, capsys):
    assert main(["scenario", "check", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml: no such file" in capsys.readouterr().err
    assert main(["scenario", "check", "garage"]) == 2
    assert "'garage' is neither a scenario file nor a built-in" in capsys.readouterr().err
    assert main(["scenario", "show", "garage"]) == 2


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------


def test_cli_check_prints_resolved_configuration_and_hash(capsys):
    h = builtin("parking").config_hash()
    assert main(["scenario", "check", "parking"]) == 0
    out = capsys.readouterr().out
    assert out.rstrip().endswith(f"# config_hash: {h}")
    assert "base-policy radius = FoV diagonal = 28.2842712474619" in out
    assert main(["scenario", "check", "parking-authors", "--format", "json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config_hash"] == builtin("parking-authors").config_hash()
    assert doc["scenario"]["agents"][0]["d0"] == 40.0 and doc["scenario"]["truth"]["n_targets"] == 4


def test_cli_list_and_usage(capsys):
    assert main(["scenario", "list"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("parking ") and "parking-authors" in out
    assert main([]) == 2  # a command is required
    assert main(["scenario", "frobnicate"]) == 2
    assert main(["--help"]) == 0
    capsys.readouterr()


def test_python_m_jaxmtt_and_no_jax_import():
    out = _run("-m", "jaxmtt", "scenario", "list")
    assert out.returncode == 0 and "parking-authors" in out.stdout
    code = (
        "import sys; from jaxmtt.cli import main; "
        "rc = main(['scenario', 'check', 'parking']); "
        "assert 'jax' not in sys.modules, 'jax imported'; sys.exit(rc)"
    )
    out = _run("-c", code)
    assert out.returncode == 0, out.stderr


# ---------------------------------------------------------------------------------------------
# Issue 15: simple polygons, ignored settings, the table of malformed inputs in the docs
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pts", "problem"),
    [
        ([(0, 0), (10, 0), (10, 10), (0, 10)], None),
        ([(0, 0), (10, 0), (10, 4), (4, 4), (4, 10), (0, 10)], None),  # concave "L"
        ([(0, 0), (10, 10), (10, 0), (0, 10)], "edge 0 ([0.0, 0.0] -> [10.0, 10.0]) meets edge 2"),
        ([(0, 0), (10, 0), (10, 10), (5, 0), (0, 10)], "meets"),  # a vertex on another edge
        ([(0, 0), (10, 0), (5, 0), (5, 5)], "overlap (the boundary folds back)"),
        ([(0, 0), (4, 0), (4, 4), (0, 0), (-4, 4)], "vertex 3 [0.0, 0.0] repeats vertex 0"),
    ],
)
def test_polygon_simplicity(pts, problem):
    from jaxmtt.config import polygon_simplicity_problem

    got = polygon_simplicity_problem([tuple(map(float, p)) for p in pts])
    assert got is None if problem is None else problem in got, got
    if problem is None:
        MapConfig(polygons=(tuple(pts),))
    else:
        with pytest.raises(ConfigError, match="is not a simple polygon"):
            MapConfig(polygons=(tuple(pts),))


def test_settings_the_kind_ignores_are_warned_about(tmp_path, capsys):
    f = _write(
        tmp_path,
        _BASE
        + '[truth]\nkind = "levy"\nn_targets = 3\nbend = 0.1\n[[truth.add_routes]]\n'
        + "start = [0, 0]\nend = [5, 5]\n[tracker]\nlbp_iterations = 30\n",
    )
    assert main(["scenario", "check", str(f)]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f'warning: {f}: truth.bend, truth.add_routes are ignored with truth.kind = "levy" (free '
        "Levy flights have uniform headings and, with n_targets given, routes only count "
        "targets); remove them, or choose the kind that reads them (docs/scenario.md, Truth "
        "kinds)",
        f'warning: {f}: tracker.lbp_iterations is ignored with tracker.association = "exact" (it '
        'is read by "lbp" only); remove it, or set association = "lbp"',
    ]
    # a complete file written by `scenario show` (every key, default values) stays quiet
    assert main(["scenario", "show", "parking"]) == 0
    shown = _write(tmp_path, capsys.readouterr().out.replace('kind = "route"', 'kind = "levy"'))
    assert main(["scenario", "check", str(shown)]) == 0
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "[truth]\nper_trial = true\ntruth_seed = 7\n",
            "truth.truth_seed = 7 is not used with truth.per_trial = true",
        ),
        ("[planner]\nbelief_tracks = 3\n", "planner.belief_tracks = 3 is smaller than the 4"),
        (  # every UAV starts 2 km away; 40 s at 5 m/s and a 20-40 m camera reach ~230 m
            "[map]\nx_range = [-40.0, 3000.0]\ny_range = [-20.0, 3000.0]\n"
            "[[agents]]\nstart = [2500.0, 2500.0]\n[[agents]]\nstart = [2600.0, 2400.0]\n",
            "no UAV can reach any target within the trial's 40 s",
        ),
    ],
)
def test_suspicious_settings_warn_and_strict_makes_them_errors(tmp_path, capsys, text, expected):
    f = _write(tmp_path, _BASE + text)
    assert main(["scenario", "check", str(f)]) == 0
    out = capsys.readouterr()
    (line,) = out.err.splitlines()
    assert line.startswith(f"warning: {f}: {expected}") and "valid" in out.out
    assert main(["scenario", "check", str(f), "--strict"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {f}: {expected}") and line.endswith("(--strict)")
    # one step short of the rule stays quiet
    quiet = {
        "truth_seed": _BASE + "[truth]\nper_trial = false\ntruth_seed = 7\n",
        "belief_tracks": _BASE + "[planner]\nbelief_tracks = 4\n",
        "no UAV": _BASE
        + "[map]\nx_range = [-40.0, 3000.0]\ny_range = [-20.0, 3000.0]\n"
        + "[[agents]]\nstart = [2500.0, 2500.0]\n[[agents]]\nstart = [120.0, 60.0]\n",
    }
    key = next(k for k in quiet if k in expected)
    g = _write(tmp_path, quiet[key], "quiet.toml")
    assert main(["scenario", "check", str(g), "--strict"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_reach_rule_uses_the_route_segments():
    import numpy as np

    from jaxmtt.config.scenario_checks import target_distances

    sc = builtin("parking")
    d = target_distances(sc)
    assert d.shape == (sc.n_agents, sc.num_targets)
    # brute force: the distance from each start to points densely sampled along each route
    for j, r in enumerate(sc.truth.routes):
        pts = np.asarray([r.start, *r.waypoints, r.end], float)
        dense = np.concatenate(
            [
                a + np.linspace(0, 1, 2001)[:, None] * (b - a)
                for a, b in zip(pts[:-1], pts[1:], strict=True)
            ]
        )
        for i, a in enumerate(sc.agents):
            ref = np.min(np.linalg.norm(dense - np.asarray(a.start), axis=-1))
            assert abs(d[i, j] - ref) < 0.05


def test_every_malformed_case_is_in_the_docs_table():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "scenario.md").read_text()
    table = doc.split("## Malformed inputs and their messages", 1)[1]
    for case, (_, message) in MALFORMED.items():
        assert f"| `{case}` |" in table, case
        assert message in table, (case, message)
