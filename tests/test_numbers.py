"""Numbers as data: a scenario's shape (static) and numbers (data), sweeps' parsing, messages."""

import dataclasses
import os

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.config import ConfigError
from jaxmtt.config.toml_io import load_scenario
from jaxmtt.experiments.report import default_window, parse_window
from jaxmtt.experiments.sweep import parse_sweep, point_name, shape_groups, sweep_points
from jaxmtt.numbers import LABEL, Number, TruthShape, fill, number_paths, replace, split
from jaxmtt.utils.stderr_filter import NOTE, filtered


@pytest.fixture(scope="module")
def parking():
    return load_scenario("parking")


def _with(sc, **changes):
    out = sc
    for path, value in changes.items():
        part, field = path.split("__")
        out = dataclasses.replace(
            out, **{part: dataclasses.replace(getattr(out, part), **{field: value})}
        )
    return out


def test_numbers_only_edits_keep_the_shape_and_structure_edits_change_it(parking):
    shape, numbers = split(parking)
    agents = tuple(
        dataclasses.replace(a, v_max=7.0, v0=6.0, sensor=dataclasses.replace(a.sensor, alpha=0.3))
        for a in parking.agents
    )
    numbers_only = [
        _with(parking, tracker__p_d=0.7, sim__dt=0.25, consensus__comm_range=50.0),
        _with(parking, planner__de_f=0.5, planner__mwtp_gamma=2.0, sim__noise_scale=0.5),
        dataclasses.replace(parking, agents=agents, target_sigma_a=2.0),
        _with(parking, map__rects=((0.0, 1.0, 2.0, 3.0),) * len(parking.map.rects)),
        _with(parking, truth__truth_seed=9, truth__speed_range=(0.5, 1.0)),  # truth: an argument
        dataclasses.replace(parking, name="my-lot", target_sigma_a=2.0),  # a label is no shape
    ]
    for sc in numbers_only:
        s2, n2 = split(sc)
        assert s2 == shape and hash(s2) == hash(shape) and repr(s2) == repr(shape)
        assert len(n2) == len(numbers)
    assert shape.name == LABEL and fill(shape, numbers).name == LABEL  # no name in a program
    structure = [
        _with(parking, tracker__max_tracks=9),
        _with(parking, planner__horizon=3),
        _with(parking, tracker__association="lbp"),
        _with(parking, sim__epochs=10),
        _with(parking, sim__clutter_rate=1e-4),  # 0 draws no clutter at all: another program
        _with(parking, map__rects=parking.map.rects[:2]),
        dataclasses.replace(parking, agents=parking.agents[:2]),
    ]
    for sc in structure:
        assert split(sc)[0] != shape
    # between two positive clutter rates only a number changes
    a, b = _with(parking, sim__clutter_rate=1e-4), _with(parking, sim__clutter_rate=2e-4)
    assert split(a)[0] == split(b)[0]


def test_fill_restores_the_numbers_and_the_paths_name_them(parking):
    shape, numbers = split(parking)
    paths = number_paths(parking)
    assert len(paths) == len(numbers)
    assert "agents[1].sensor.alpha" in paths and "tracker.p_g" in paths and "sim.dt" in paths
    assert "map.rects" in paths and "agents[0].start" in paths
    assert not any(p.startswith("truth") for p in paths)  # the truth is not in the numbers
    assert isinstance(shape.truth, TruthShape) and shape.num_targets == parking.num_targets
    assert isinstance(shape.agents[0].sensor.alpha, Number)
    back = fill(shape, numbers)
    assert float(back.agents[1].sensor.alpha) == parking.agents[1].sensor.alpha
    np.testing.assert_array_equal(back.map.rects, np.asarray(parking.map.rects))
    assert back.tracker.max_tracks == parking.tracker.max_tracks  # structure untouched
    assert back.planner.reward == parking.planner.reward
    with pytest.raises(ValueError, match="numbers"):
        fill(shape, numbers[:-1])
    with pytest.raises(ValueError, match="more"):
        fill(shape, (*numbers, 1.0))
    # replace() changes a field without validation (numbers may be tracers there)
    g = replace(back.planner, horizon=1)
    assert g.horizon == 1 and g.de_f is back.planner.de_f
    with pytest.raises(TypeError, match="no field"):
        replace(back.planner, nonsense=1)


def test_polygons_of_different_sizes_are_one_number_each(parking):
    polys = (
        ((0.0, 60.0), (20.0, 60.0), (20.0, 70.0), (5.0, 75.0)),
        ((60.0, 0.0), (70.0, 5.0), (65.0, 10.0)),
    )
    sc = _with(parking, map__polygons=polys)
    paths = number_paths(sc)
    assert "map.polygons[0]" in paths and "map.polygons[1]" in paths
    shape, numbers = split(sc)
    assert [
        n.shape for n, p in zip(numbers, paths, strict=True) if p.startswith("map.polygons")
    ] == [
        (4, 2),
        (3, 2),
    ]
    moved = _with(parking, map__polygons=tuple(tuple((x + 1, y) for x, y in p) for p in polys))
    assert split(moved)[0] == shape
    from jaxmtt.world.occlusion import make_occlusion, map_occlusion

    occ = map_occlusion(fill(shape, [jnp.asarray(n) for n in numbers]).map)
    ref = make_occlusion(sc.map.rects, sc.map.polygons)  # the Python-list path
    np.testing.assert_array_equal(occ.rects, ref.rects)
    np.testing.assert_array_equal(occ.polys, ref.polys)


def test_sweep_options_are_parsed_and_points_validated(parking):
    axes = parse_sweep(["agents[*].alpha=0.05,0.2", "tracker.p_d=0.8,0.9"])
    assert [a.key for a in axes] == ["agents[*].alpha", "tracker.p_d"]
    points = sweep_points(parking, axes)
    assert len(points) == 4
    assert points[1].name == "agents[*].alpha=0.05,tracker.p_d=0.9"
    assert all(a.sensor.alpha == 0.2 for a in points[2].scenario.agents)
    assert points[1].scenario.tracker.p_d == 0.9
    assert shape_groups(points) == 1
    one = sweep_points(parking, parse_sweep(["agents[1].alpha=0.3"]))[0].scenario
    assert [a.sensor.alpha for a in one.agents] == [0.1, 0.3, 0.12]
    assert shape_groups(sweep_points(parking, parse_sweep(["planner.horizon=2,3"]))) == 2
    assert point_name({"sim.dt": 0.1}) == "sim.dt=0.1"
    for bad, match in [
        (["tracker.p_d"], "KEY=V1,V2"),
        (["tracker.p_d=a"], "not a number"),
        (["tracker.p_d=0.5,0.5"], "repeated"),
        (["tracker..p_d=1"], "dotted key"),
        (["sim.dt=0.1", "sim.dt=0.2"], "twice"),
        (["sim.dt=inf"], "finite"),
    ]:
        with pytest.raises(ValueError, match=match):
            parse_sweep(bad)
    for bad, match in [
        (["tracker.nonsense=1"], "no key 'nonsense'"),
        (["agents[7].alpha=0.1"], "allowed indices 0 to 2"),
        (["tracker.association=1"], "not a number"),
        (["tracker.p_d=1.5"], r"tracker\.p_d.*\(0(\.0)?, 1(\.0)?\]"),  # names field and range
    ]:
        with pytest.raises(ValueError, match=match):
            sweep_points(parking, parse_sweep(bad))


def test_report_window_default_and_option(parking):
    assert default_window(parking) == (15.0, 35.0)
    short = _with(parking, sim__epochs=20)
    assert default_window(short) == (15.0, 20.0)  # clipped to the trial
    assert default_window(_with(parking, sim__epochs=10)) is None
    assert default_window(dataclasses.replace(parking, name="my-lot")) is None
    assert parse_window("10,30") == (10.0, 30.0) and parse_window("none") is None
    for bad in ("10", "30,10", "a,b", "-1,3"):
        with pytest.raises(ValueError, match="--window"):
            parse_window(bad)


def test_xla_slow_compile_banner_is_replaced_by_one_line(capfd):
    with filtered():
        os.write(2, b"before\n")
        os.write(2, b"E1215 11:00:00.0 1 slow_operation_alarm.cc:73] \n" + b"*" * 32 + b"\n")
        os.write(2, b"[Compiling module jit_run] Very slow compile? If you want to file a bug\n")
        os.write(2, b"*" * 32 + b"\nafter\n")
        os.write(2, b"Very slow compile? again\n")
    err = capfd.readouterr().err
    assert "before\n" in err and "after\n" in err
    assert "Very slow compile" not in err and "*****" not in err
    assert err.count(NOTE.decode()) == 1


def test_config_error_for_bad_numbers_is_unchanged(parking):
    with pytest.raises(ConfigError, match="tracker.p_d"):
        _with(parking, tracker__p_d=2.0)


def test_progress_off_a_terminal_prints_plain_lines(capsys, monkeypatch):
    from jaxmtt.experiments.run import Progress

    bar = Progress(3, "base", eta=lambda: 2.0)
    assert not bar.tty  # pytest captures stderr: not a terminal
    bar.message("base: compiling the trial program")
    bar.update(0)  # nothing done yet: no line
    bar.update(1)
    bar.label = "greedy"
    bar.update(1)  # within Progress.every of the last line: no line
    bar.update(1)  # the end: always a line
    err = capsys.readouterr().err
    assert "\r" not in err and "\033" not in err
    lines = err.splitlines()
    assert lines[0] == "base: compiling the trial program"
    assert lines[1].startswith("base: 1/3 trials") and "ETA 2.0 s" in lines[1]
    assert lines[2].startswith("greedy: 3/3 trials") and len(lines) == 3


def test_small_runs_default_to_this_process():
    from jaxmtt.experiments.run import small_run

    assert small_run(["base"], 10)  # the README's default job
    assert small_run(["base", "greedy"], 1) and small_run(["greedy"], 2)
    assert not small_run(["base"], 13)
    assert not small_run(["agent-by-agent"], 10)  # long trials: the worker processes pay
    assert not small_run(["base"], 2, sweep_axes=1)


def test_cpu_emitters_choice_and_its_error(monkeypatch, capsys):
    import jax

    from jaxmtt.cli import main
    from jaxmtt.sim.closed_loop import CPU_COMPILER_OPTIONS, trial_compiler_options

    monkeypatch.setenv("JAXMTT_CPU_EMITTERS", "fusion")
    assert trial_compiler_options("agent-by-agent") is None
    monkeypatch.setenv("JAXMTT_CPU_EMITTERS", "elemental")
    if jax.default_backend() == "cpu":
        assert trial_compiler_options("agent-by-agent") == CPU_COMPILER_OPTIONS
    monkeypatch.setenv("JAXMTT_CPU_EMITTERS", "llvm")
    assert main(["run", "--scenario", "parking", "--trials", "1", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert "JAXMTT_CPU_EMITTERS must be one of elemental, fusion, got 'llvm'" in err
