"""`jaxmtt.plots`: the paper's figures, the trial GIF and the `jaxmtt plot DIR` command.

One tiny results directory (parking lot, 6 epochs, 2 trials of the base policy) is built once per
module with the compiled trial function; the figures are checked through their artists (one
trajectory per target, one FoV per UAV, one OSPA line per policy), the written files through
their pixels / headers / frame counts.
"""

import dataclasses
import json
import subprocess
import sys

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.patches import Ellipse, Rectangle
from PIL import Image

from jaxmtt.cli import main
from jaxmtt.config.builtin_scenarios import builtin
from jaxmtt.experiments.results import load_results
from jaxmtt.plots import (
    animate_trial,
    fov_square,
    ospa_figure,
    save_figure,
    scenario_figure,
    trial_figure,
)
from jaxmtt.types import CONFIRMED

EPOCHS = 6

# The module fixture runs the compiled trial function; the drawing itself uses no JAX.
pytestmark = pytest.mark.jitted


#: A custom policy, given to `jaxmtt run` as an import path (docs/extending.md): every UAV flies
#: east at its base-policy speed.
CUSTOM_MODULE = """
import jax.numpy as jnp


def fly_east(key, state, params):
    return jnp.stack([params.v0, jnp.zeros_like(params.v0)], axis=-1)
"""
CUSTOM = "jaxmtt_test_custom_policies:fly_east"


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory):
    """`jaxmtt run --policy base,<module>:fly_east`: the built-in and a custom policy."""
    root = tmp_path_factory.mktemp("plots")
    (root / "jaxmtt_test_custom_policies.py").write_text(CUSTOM_MODULE)
    out = root / "res"
    args = ["run", "--policy", f"base,{CUSTOM}", "--epochs", str(EPOCHS), "--trials", "2"]
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(root))
        mp.setenv("JAXMTT_CACHE_DIR", "off")
        assert main([*args, "--seed", "0", "--workers", "1", "--quiet", "--out", str(out)]) == 0
        yield out


@pytest.fixture(scope="module")
def results(results_dir):
    return load_results(results_dir)


@pytest.fixture(scope="module")
def trial(results):
    return results.trial("base", 0)


def _by_gid(ax, prefix, kind=None):
    artists = [*ax.lines, *ax.patches, *ax.collections]
    return [
        a
        for a in artists
        if (a.get_gid() or "").startswith(prefix) and (kind is None or isinstance(a, kind))
    ]


def test_fov_square_is_the_cameras_field_of_view():
    import jax.numpy as jnp

    from jaxmtt.sensors.camera import in_fov

    center, fov = np.array([3.0, -2.0]), 20.0
    x0, y0, side = fov_square(center, fov)
    inside = np.array([[x0, y0], [x0 + side, y0 + side], [x0 + 0.01, y0 + side - 0.01]])
    outside = np.array([[x0 - 0.01, y0], [x0, y0 + side + 0.01]])
    assert bool(jnp.all(in_fov(jnp.asarray(center), jnp.asarray(inside), fov)))
    assert not bool(jnp.any(in_fov(jnp.asarray(center), jnp.asarray(outside), fov)))


def test_scenario_figure_has_one_trajectory_per_target_and_one_fov_per_uav(results, trial):
    sc = results.scenario
    fig = scenario_figure(sc, trial["truth_pos"], trial["truth_exists"])
    (ax,) = fig.axes
    truth = _by_gid(ax, "truth-", LineCollection)
    assert len(truth) == trial["truth_pos"].shape[1] == sc.num_targets
    # every segment lies on the trajectory, colours run from dark (start) to light (end)
    for k, lc in enumerate(truth):
        assert len(lc.get_segments()) == int(np.sum(trial["truth_exists"][:-1, k]))
        grey = lc.get_colors()[:, :3].mean(axis=1)
        assert grey[0] < grey[-1]
    fovs = _by_gid(ax, "fov-", Rectangle)
    assert len(fovs) == sc.n_agents
    for i, (agent, r) in enumerate(zip(sc.agents, fovs, strict=True)):
        assert r.get_gid() == f"fov-{i}"
        assert r.get_width() == r.get_height() == agent.sensor.fov
        assert np.allclose(r.get_xy(), np.asarray(agent.start) - agent.sensor.fov / 2)
    assert len(_by_gid(ax, "uav-")) == sc.n_agents
    assert len(_by_gid(ax, "vegetation-")) == len(sc.map.rects) + len(sc.map.polygons)
    assert ax.get_aspect() == 1.0
    assert "(m)" in ax.get_xlabel() and "(m)" in ax.get_ylabel()
    assert ax.get_legend() is not None


def test_trial_figure_draws_paths_fovs_and_final_tracks(results, trial):
    sc = results.scenario
    fig = trial_figure(sc, trial, every=2)
    (ax,) = fig.axes
    assert len(_by_gid(ax, "uav-path-")) == sc.n_agents
    assert len(_by_gid(ax, "truth-", LineCollection)) == sc.num_targets
    n_fov = len(range(0, EPOCHS + 1, 2))  # epochs 0, 2, 4, 6
    assert len(_by_gid(ax, "fov-", Rectangle)) == sc.n_agents * n_fov
    confirmed = trial["tracks_status"][-1] == CONFIRMED
    for i in range(sc.n_agents):
        (marks,) = _by_gid(ax, f"track-{i}")
        assert len(marks.get_xdata()) == int(confirmed[i].sum())
    assert len(_by_gid(ax, "track-ellipse-", Ellipse)) == int(confirmed.sum())
    assert ax.get_aspect() == 1.0 and "(m)" in ax.get_xlabel()
    with pytest.raises(ValueError, match="every"):
        trial_figure(sc, trial, every=0)


def test_ospa_figure_one_line_per_policy_with_ci_band(results):
    fig = ospa_figure(results)
    (ax,) = fig.axes
    lines = _by_gid(ax, "ospa-base")
    assert len(ax.get_lines()) == 2 and len(lines) == 1
    assert [ln.get_gid() for ln in ax.get_lines()] == ["ospa-base", f"ospa-{CUSTOM}"]
    assert "2 trials" in lines[0].get_label()
    t, y = lines[0].get_data()
    ref = results.ospa_fleet("base").mean(axis=0)
    assert np.allclose(y, ref) and np.allclose(t, np.arange(1, EPOCHS + 1) * 1.0)
    assert len(_by_gid(ax, "ospa-ci-base")) == 1
    assert "c = 40" in ax.get_title() and "p = 2" in ax.get_title()
    assert "(s)" in ax.get_xlabel() and "(m)" in ax.get_ylabel()
    # the same curve from the summary dictionary
    fig2 = ospa_figure(results.summary)
    assert np.allclose(fig2.axes[0].get_lines()[0].get_ydata(), ref, atol=1e-5)
    with pytest.raises(ValueError, match="greedy"):
        ospa_figure(results, policies=["greedy"])


def test_ospa_figure_distinguishes_policies_without_colour():
    t = [1.0 * (e + 1) for e in range(40)]
    pols = ["base", "greedy", "agent-by-agent", "all-at-once", "mine"]
    summary = {
        "ospa": {"c": 40.0, "p": 2.0},
        "policies": {
            p: {"time_s": t, "ospa_mean": [5.0 + j] * 40, "ospa_ci95": [1.0] * 40, "trials": 50}
            for j, p in enumerate(pols)
        },
    }
    fig = ospa_figure(summary)
    (ax,) = fig.axes
    lines = ax.get_lines()
    assert [ln.get_gid() for ln in lines] == [f"ospa-{p}" for p in pols]
    styles = {(str(ln.get_linestyle()), ln.get_marker()) for ln in lines}
    assert len(styles) == len(pols)  # readable in greyscale
    assert all("50 trials" in ln.get_label() for ln in lines)
    assert len(_by_gid(ax, "handoff")) == 1
    assert len(ospa_figure(summary, handoff=None, policies=["greedy"]).axes[0].get_lines()) == 1


def test_save_figure_writes_png_and_pdf(results, trial, tmp_path):
    fig = scenario_figure(results.scenario, trial["truth_pos"], trial["truth_exists"])
    paths = save_figure(fig, tmp_path / "sub" / "scen", dpi=100)
    assert [p.name for p in paths] == ["scen.png", "scen.pdf"]
    img = mpimg.imread(paths[0])
    w, h = fig.get_size_inches() * 100
    assert abs(img.shape[0] - h) <= 1 and abs(img.shape[1] - w) <= 1  # size * dpi
    assert img[..., :3].std() > 0.05  # not blank
    assert paths[1].read_bytes()[:4] == b"%PDF"
    # vector files are reproducible (no date, fixed ids)
    a = save_figure(fig, tmp_path / "a", formats=("pdf", "svg"))
    b = save_figure(fig, tmp_path / "b", formats=("pdf", "svg"))
    assert all(x.read_bytes() == y.read_bytes() for x, y in zip(a, b, strict=True))
    with pytest.raises(ValueError, match="png"):
        save_figure(fig, tmp_path / "x", formats=("jpg",))


def test_animate_trial_one_frame_per_epoch(results, trial, tmp_path):
    path = animate_trial(results.scenario, trial, tmp_path / "a.gif", fps=5, dpi=40)
    with Image.open(path) as im:
        assert im.n_frames == EPOCHS
        assert im.size[0] > 100
    with pytest.raises(ValueError, match="agents"):
        animate_trial(results.scenario, trial, tmp_path / "b.gif", agents=[7])


def test_plot_command_writes_every_figure(results_dir, tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["plot", str(results_dir), "--out", str(out), "--dpi", "60"]) == 0
    printed = capsys.readouterr().out.split()
    # no search map in the parking lot: held, but no calibration or search_map figure
    names = {"scenario", "ospa", "trial_base_00000", "metrics", "ospa_uavs_base", "held"}
    expected = {f"{n}.{f}" for n in names for f in ("png", "pdf")} | {"trial_base_00000.gif"}
    assert {p.split("/")[-1] for p in printed} == expected
    assert {p.name for p in out.iterdir()} == expected
    for name in names:
        img = mpimg.imread(out / f"{name}.png")
        assert img[..., :3].std() > 0.05
        assert (out / f"{name}.pdf").read_bytes()[:4] == b"%PDF"
    with Image.open(out / "trial_base_00000.gif") as im:
        assert im.n_frames == EPOCHS
    # default folder DIR/figures, another trial, one format, no GIF
    args = ["plot", str(results_dir), "--trial", "1", "--formats", "png", "--no-gif"]
    assert main([*args, "--policy", "base"]) == 0
    got = {p.name for p in (results_dir / "figures").iterdir()}
    assert got == {
        "scenario.png",
        "ospa.png",
        "trial_base_00001.png",
        "metrics.png",
        "ospa_uavs_base.png",
        "held.png",
    }


@pytest.mark.parametrize(
    ("extra", "option", "allowed"),
    [
        (["--policy", "greedy"], "--policy", "base"),
        (["--trial", "5"], "--trial", "0-1"),
        (["--trial", "-1"], "--trial", ">= 0"),
        (["--formats", "png,jpg"], "--formats", "png, pdf, svg"),
        (["--dpi", "0"], "--dpi", "[20, 1200]"),
    ],
)
def test_plot_command_rejects_bad_options(results_dir, tmp_path, capsys, extra, option, allowed):
    assert main(["plot", str(results_dir), "--out", str(tmp_path), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and option in err and allowed in err
    assert not list(tmp_path.iterdir())  # nothing written


def test_plot_command_rejects_a_directory_without_results(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err
    assert "DIR" in err and "not a jaxmtt results directory" in err
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "config.json").write_text(
        json.dumps(
            {
                "config_hash": builtin("parking").config_hash(),
                "seed": 0,
                "config": builtin("parking").to_dict(),
            }
        )
    )
    assert main(["plot", str(tmp_path / "empty")]) == 2
    assert "no finished trials" in capsys.readouterr().err


def test_plot_help_documents_every_option(capsys):
    assert main(["plot", "--help"]) == 0
    text = capsys.readouterr().out
    for opt in ("DIR", "--out", "--policy", "--trial", "--formats", "--no-gif", "--dpi"):
        assert opt in text


def test_plot_cli_module_imports_neither_matplotlib_nor_jax():
    code = (
        "import sys, jaxmtt.cli.plot, jaxmtt.plots.directory, jaxmtt.plots; "
        "bad = [m for m in ('matplotlib', 'jax') if m in sys.modules]; "
        "sys.exit(f'imported {bad}' if bad else 0)"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_metrics_figures_show_ospa_beside_gospa_and_per_uav_ospa(results):
    from jaxmtt.experiments.tracking_report import tracking_series
    from jaxmtt.plots.metrics_figures import agent_ospa_figure, metrics_figure

    fig = metrics_figure(results, handoff=(2.0, 4.0))
    axes = fig.axes
    assert len(axes) == 4
    ref = results.ospa_fleet("base").mean(axis=0)
    (ospa_line,) = _by_gid(axes[0], "ospa-base", kind=type(axes[0].get_lines()[0]))
    # the numpy OSPA of the metrics module equals the OSPA the trial stored (JAX auction)
    assert np.allclose(ospa_line.get_ydata(), ref, atol=1e-4)
    series = tracking_series(results, "base")
    (g,) = [ln for ln in axes[1].get_lines() if ln.get_gid() == "gospa-base"]
    assert np.allclose(g.get_ydata(), series["gospa"].mean(axis=0))
    # GOSPA^2 >= (c^2 / 2) (missed + false) on every trial and epoch
    card = 40.0**2 / 2 * (series["missed"] + series["false"])
    assert np.all(series["gospa"] ** 2 >= card - 1e-6) and series["gospa"].max() > 0
    for ax in axes:
        x0, x1 = ax.get_xlim()
        assert x0 == 0.0 and x1 == EPOCHS * 1.0
        assert len(_by_gid(ax, "handoff")) == 1
    fig = agent_ospa_figure(results, "base")
    (ax,) = fig.axes
    n = results.scenario.n_agents
    uav = [ln for ln in ax.get_lines() if (ln.get_gid() or "").startswith("ospa-uav")]
    assert [ln.get_label() for ln in uav] == [f"UAV {i + 1}" for i in range(n)]
    (fleet,) = [ln for ln in ax.get_lines() if ln.get_gid() == "ospa-fleet"]
    assert np.allclose(fleet.get_ydata(), ref, atol=1e-5)  # the fleet = the mean of the UAVs
    with pytest.raises(ValueError, match="greedy"):
        agent_ospa_figure(results, "greedy")


def test_export_writes_truth_uavs_and_tracks(results, results_dir, tmp_path, capsys):
    import csv

    out = tmp_path / "csv"
    args = ["export", str(results_dir), "--out", str(out), "--trial", "1", "--policy", "base"]
    assert main(args) == 0
    assert {p.split("/")[-1] for p in capsys.readouterr().out.split()} == {
        "truth.csv",
        "uavs.csv",
        "tracks.csv",
    }
    trial = results.trial("base", 1)
    with open(out / "tracks.csv") as f:
        rows = list(csv.DictReader(f))
    status = trial["tracks_status"]
    assert len(rows) == int(np.sum(status > 0))  # one row per non-empty slot, UAV, epoch
    r = rows[-1]
    e, i, s = int(r["epoch"]) - 1, int(r["uav"]) - 1, int(r["slot"])
    assert r["status"] == {1: "tentative", 2: "confirmed"}[int(status[e, i, s])]
    assert np.allclose([float(r["x"]), float(r["var_y"])],
                       [trial["tracks_mean"][e, i, s, 0], trial["tracks_cov"][e, i, s, 1, 1]],
                       rtol=1e-6)  # fmt: skip
    assert float(r["time_s"]) == pytest.approx((e + 1) * results.scenario.sim.period)
    with open(out / "truth.csv") as f:
        truth = list(csv.DictReader(f))
    S, K = trial["truth_exists"].shape
    assert len(truth) == S * K and {int(t["trial"]) for t in truth} == {1}
    last = truth[-1]
    assert int(last["target"]) == K and float(last["y"]) == pytest.approx(
        float(trial["truth_pos"][-1, -1, 1]), rel=1e-6
    )
    with open(out / "uavs.csv") as f:
        assert sum(1 for _ in f) == 1 + S * results.scenario.n_agents
    assert main(["export", str(results_dir), "--policy", "greedy"]) == 2
    assert "greedy" in capsys.readouterr().err
    assert main(["export", str(results_dir), "--trial", "7"]) == 2
    assert "--trial 7" in capsys.readouterr().err


def test_custom_policy_goes_through_report_merge_verify_and_plot(results_dir, tmp_path, capsys):
    from jaxmtt.experiments.tracking_report import tracking_rows

    results = load_results(results_dir)
    assert results.policies == ["base", CUSTOM]  # the name as given on the command line
    east = results.trial(CUSTOM, 0)
    # the custom policy did fly: every commanded velocity after the first epoch points east
    v0 = np.array([a.v0 for a in results.scenario.agents])
    assert np.allclose(east["control"][1:, :, 0], v0) and np.allclose(east["control"][1:, :, 1], 0)
    # report: the custom policy in the OSPA table, the paired differences and tracking metrics
    capsys.readouterr()
    assert main(["report", str(results_dir), "--out", str(tmp_path / "r.md")]) == 0
    text = capsys.readouterr().out
    rows = [ln for ln in text.splitlines() if ln.startswith(f"| {CUSTOM} |")]
    # summary table, paired differences against base, tracking metrics, search and discovery
    assert len(rows) == 4, text
    (row,) = [r for r in tracking_rows(results) if r["policy"] == CUSTOM]
    cells = [c.strip() for c in rows[2].strip("|").split("|")]
    assert cells[1] == "2" and cells[3].startswith(f"{row['gospa']:.2f}")
    assert cells[7].startswith(f"{row['switches']:.2f}")
    assert "label switches" in text and "GOSPA loc" in text
    # merge into a new directory: byte-identical trial files, then verify and plot it
    merged = tmp_path / "merged"
    assert main(["merge", str(results_dir), "--out", str(merged)]) == 0
    a = (results_dir / "trials" / CUSTOM / "00001.npz").read_bytes()
    assert (merged / "trials" / CUSTOM / "00001.npz").read_bytes() == a
    assert main(["verify", str(merged)]) == 0
    figs = tmp_path / "figs"
    args = ["plot", str(merged), "--policy", CUSTOM, "--out", str(figs), "--formats", "png"]
    assert main([*args, "--no-gif", "--dpi", "40"]) == 0
    stem = "jaxmtt_test_custom_policies_fly_east"
    assert {p.name for p in figs.iterdir()} == {
        "scenario.png",
        "ospa.png",
        "metrics.png",
        f"trial_{stem}_00000.png",
        f"ospa_uavs_{stem}.png",
        "held.png",
    }
    # an import path that does not resolve is refused before anything runs
    capsys.readouterr()
    assert main(["run", "--policy", "base,no_such_module_xyz:f", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "no_such_module_xyz" in err and "PYTHONPATH" in err and not (tmp_path / "x").exists()


def test_figures_stay_inside_their_axes():
    # a target starting on the map's left edge and walking right: its label "T1" would point
    # left, out of the map; a UAV starting in a corner: its FoV square is clipped to the axes
    sc = builtin("parking")
    sc = dataclasses.replace(
        sc, agents=(dataclasses.replace(sc.agents[0], start=(-40.0, 80.0)), *sc.agents[1:])
    )
    S = 11
    x0 = sc.map.x_range[0]
    truth = np.zeros((S, 2, 2))
    truth[:, 0, 0] = x0 + np.linspace(0.0, 30.0, S)
    truth[:, 0, 1] = 30.0
    truth[:, 1] = [50.0, 50.0]
    fig = scenario_figure(sc, truth, np.ones((S, 2), bool))
    (ax,) = fig.axes
    fig.draw_without_rendering()
    frame = ax.get_window_extent()
    (label,) = [t for t in ax.texts if t.get_text() == "T1"]
    box = label.get_window_extent()
    assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 <= box.y1 <= frame.y1
    (fov,) = _by_gid(ax, "fov-0", Rectangle)
    assert fov.get_clip_on() and fov.get_clip_box().bounds == ax.bbox.bounds
    legend = ax.get_legend().get_window_extent()
    assert legend.x0 >= frame.x1  # the legend is beside the map, not on it
    # the hand-off shading is not grey: the base policy's grey band stays apart from it
    fig = ospa_figure({"policies": {"base": {"time_s": [20.0], "ospa_mean": [1.0],
                                             "ospa_ci95": [0.5], "trials": 2}}})  # fmt: skip
    (shade,) = _by_gid(fig.axes[0], "handoff")
    r, g, b, _ = shade.get_facecolor()
    assert max(r, g, b) - min(r, g, b) > 0.05
