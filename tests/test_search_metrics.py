"""Search-and-track metrics, their report tables and figures, on hand-made trials.

Every metric is checked against an independent loop written here (plain Python over epochs,
agents, tracks and targets) on synthetic trial arrays, not a simulation: first detection (with
a never-found target and a target that never exists), targets found and held, the per-agent
held rule, and the map calibration with and without the optional map arrays. The report tables
are read from a synthetic results directory; the figures are drawn from synthetic series.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
from matplotlib.image import AxesImage
from matplotlib.patches import Rectangle

from jaxmtt.config.builtin_scenarios import builtin
from jaxmtt.experiments.results import load_results
from jaxmtt.experiments.search_report import (
    finite_mean_ci95,
    metrics_series,
    search_markdown,
    search_row,
)
from jaxmtt.metrics.search import trial_search_metrics

CONF = 2
SPE, PERIOD = 2, 0.5


def _trial(seed=0, E=6, n=2, T=3, K=4, with_map=True):
    """A hand-made trial: ``E`` epochs of ``SPE`` steps, ``n`` agents, ``K`` targets.

    Target 0 is held by agent 0 from epoch 1, by agent 1 from epoch 3, by nobody at epoch 4
    (tracks 12 m off), again at epoch 5. Target 1 exists throughout but only a tentative track
    and a confirmed one 11 m away come near it: never found. Target 2 appears at sensing instant
    5 (first exists at the end of epoch 2) and is held by agent 1 from epoch 4. Target 3 never
    exists at an epoch end (only at instant 1). Positions at the instants between epoch ends
    are garbage (far away), so reading the truth at the wrong instant shows. Random false
    tracks far from every target are added with ``seed``.
    """
    rng = np.random.default_rng(seed)
    S = E * SPE + 1
    truth = rng.uniform(900.0, 1000.0, size=(S, K, 2))  # garbage except at epoch ends
    exists = np.zeros((S, K), bool)
    exists[:, :2] = True
    exists[5:, 2] = True
    exists[1, 3] = True
    ends = SPE * (np.arange(E) + 1)
    base = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0], [100.0, 100.0]])[:K]
    for e, s in enumerate(ends):
        truth[s] = base + [3.0 * e, 1.0 * e]
    mean = rng.uniform(300.0, 400.0, size=(E, n, T, 4))  # far false tracks
    status = rng.choice([0, 1, 2], size=(E, n, T))
    label = np.arange(E * n * T).reshape(E, n, T)

    def put(e, i, slot, k, off, st=CONF):
        mean[e, i, slot, :2] = truth[ends[e], k] + off
        status[e, i, slot] = st

    for e in range(E):
        if e >= 1 and e != 4:
            put(e, 0, 0, 0, [6.0, 8.0])  # exactly 10 m: held (the boundary is included)
        if e >= 3 and e != 4:
            put(e, 1, 0, 0, [0.0, -2.0])
        if e == 4:
            put(e, 0, 0, 0, [12.0, 0.0])
            put(e, 1, 0, 0, [0.0, 12.0])
        put(e, 0, 1, 1, [1.0, 0.0], st=1)  # tentative: never counts
        put(e, 1, 1, 1, [11.0, 0.0])  # confirmed but too far
        if e >= 4:
            put(e, 1, 2, 2, [0.5, 0.5])
    arrays = {
        "truth_pos": truth.astype(np.float32),
        "truth_exists": exists,
        "tracks_mean": mean.astype(np.float32),
        "tracks_status": status.astype(np.int32),
        "tracks_label": label.astype(np.int32),
        "tracks_cov": np.broadcast_to(np.eye(4, dtype=np.float32), (E, n, T, 4, 4)).copy(),
        "agent_pos": rng.uniform(0.0, 100.0, size=(S, n, 2)).astype(np.float32),
        "ospa": rng.uniform(0.0, 40.0, size=(E, n)).astype(np.float32),
    }
    arrays["ospa_fleet"] = arrays["ospa"].mean(axis=1)
    if with_map:
        arrays["search_mass"] = rng.uniform(0.0, 3.0, size=(E, n)).astype(np.float32)
        arrays["search_map"] = rng.uniform(0.0, 0.1, size=(E, 5, 7)).astype(np.float32)
    return arrays


def _reference(arrays, spe, period, radius=10.0):
    """The definitions of docs/metrics.md, "Search and discovery", as plain loops."""
    mean, status = arrays["tracks_mean"], arrays["tracks_status"]
    E, n, T = status.shape
    K = arrays["truth_pos"].shape[1]
    held_agent = np.zeros((E, n, K), bool)
    exists = np.zeros((E, K), bool)
    for e in range(E):
        s = (e + 1) * spe
        for k in range(K):
            exists[e, k] = arrays["truth_exists"][s, k]
            for i in range(n):
                for t in range(T):
                    d = math.dist(mean[e, i, t, :2], arrays["truth_pos"][s, k])
                    if exists[e, k] and status[e, i, t] == CONF and d <= radius:
                        held_agent[e, i, k] = True
    held = np.zeros((E, K), bool)
    found = np.zeros((E, K), bool)
    first = np.full(K, math.nan)
    for k in range(K):
        seen = False
        for e in range(E):
            held[e, k] = any(held_agent[e, i, k] for i in range(n))
            if held[e, k] and not seen:
                first[k] = (e + 1) * period
            seen = seen or held[e, k]
            found[e, k] = seen
        if not seen and exists[:, k].any():
            first[k] = math.inf
    frac_held, frac_found = np.full(E, math.nan), np.full(E, math.nan)
    unheld_agent = np.zeros((E, n))
    unheld_fleet = np.zeros(E)
    mass_fleet = np.zeros(E)
    for e in range(E):
        there = [k for k in range(K) if exists[e, k]]
        if there:
            frac_held[e] = sum(held[e, k] for k in there) / len(there)
            frac_found[e] = sum(found[e, k] for k in there) / len(there)
        for i in range(n):
            unheld_agent[e, i] = sum(not held_agent[e, i, k] for k in there)
        unheld_fleet[e] = sum(not held[e, k] for k in there)
        if "search_map" in arrays:
            mass_fleet[e] = sum(float(v) for v in arrays["search_map"][e].ravel())
    return {
        "held_agent": held_agent,
        "held": held,
        "found": found,
        "first": first,
        "frac_held": frac_held,
        "frac_found": frac_found,
        "unheld_agent": unheld_agent,
        "unheld_fleet": unheld_fleet,
        "mass_fleet": mass_fleet,
    }


@pytest.mark.parametrize("seed", range(3))
def test_trial_search_metrics_match_a_loop(seed):
    arrays = _trial(seed)
    m = trial_search_metrics(arrays, SPE, PERIOD)
    ref = _reference(arrays, SPE, PERIOD)
    np.testing.assert_array_equal(m.held_agent, ref["held_agent"])
    np.testing.assert_array_equal(m.held, ref["held"])
    np.testing.assert_array_equal(m.found, ref["found"])
    np.testing.assert_array_equal(m.first_detection_s, ref["first"])
    np.testing.assert_array_equal(m.frac_held, ref["frac_held"])
    np.testing.assert_array_equal(m.frac_found, ref["frac_found"])
    np.testing.assert_array_equal(m.unheld_agent, ref["unheld_agent"])
    np.testing.assert_array_equal(m.unheld_fleet, ref["unheld_fleet"])
    np.testing.assert_allclose(m.mass_fleet, ref["mass_fleet"], rtol=1e-6)
    np.testing.assert_array_equal(m.mass_agent, arrays["search_mass"])
    np.testing.assert_allclose(m.time_s, PERIOD * np.arange(1, 7))


def test_hand_made_trial_values():
    m = trial_search_metrics(_trial(), SPE, PERIOD)
    # target 0 first held at the end of epoch 1 (t = 1 s); 1 never; 2 at epoch 4; 3 never exists
    assert m.first_detection_s[0] == 1.0 and m.first_detection_s[2] == 2.5
    assert math.isinf(m.first_detection_s[1]) and math.isnan(m.first_detection_s[3])
    # epoch 4: target 0 lost by both agents, target 2 held: held 1/3, found 2/3 (0 and 2)
    assert m.frac_held[4] == pytest.approx(1 / 3) and m.frac_found[4] == pytest.approx(2 / 3)
    # agent 0 never holds target 2; agent 1 holds target 0 from epoch 3
    assert not m.held_agent[:, 0, 2].any() and m.held_agent[3, 1, 0]
    assert m.unheld_agent[5].tolist() == [2, 1] and m.unheld_fleet[5] == 1


def test_without_map_arrays_the_calibration_is_left_out():
    arrays = _trial(with_map=False)
    m = trial_search_metrics(arrays, SPE, PERIOD)
    assert m.mass_agent is None and m.mass_fleet is None
    s = metrics_series([m, m], 6)
    assert s["held"].shape == (2, 6) and s["mass_agent"].shape == (0, 6)
    assert s["mass_fleet"].shape == (0, 6)
    row = search_row([m], after=1.0)
    assert "map_trials" not in row and "mass_agent" not in row
    # only one of the two map arrays: only its half of the calibration
    half = {**arrays, "search_map": _trial()["search_map"]}
    m = trial_search_metrics(half, SPE, PERIOD)
    assert m.mass_agent is None and m.mass_fleet is not None
    with pytest.raises(ValueError, match=r"search_mass has shape \[6, 3\]"):
        trial_search_metrics({**arrays, "search_mass": np.zeros((6, 3))}, SPE, PERIOD)


def test_search_row_summaries_match_a_loop():
    trials = [_trial(seed) for seed in range(3)]
    trials[2]["truth_exists"][:] = False  # a trial without any target: nothing to find
    ms = [trial_search_metrics(a, SPE, PERIOD) for a in trials]
    after = 1.0  # epochs ending at t = 1.5, 2, 2.5, 3 s
    row = search_row(ms, after=after)
    # every (trial, target) pair with a target: trials 0, 1 hold targets 0 (1 s), 1 (inf), 2 (2.5 s)
    assert row["first_detection_median_s"] == 2.5
    assert row["never_found"] == pytest.approx(1 / 3)
    refs = [_reference(a, SPE, PERIOD) for a in trials[:2]]
    late = PERIOD * np.arange(1, 7) > after
    assert row["found_end"] == pytest.approx(np.mean([r["frac_found"][-1] for r in refs]))
    assert row["held_late"] == pytest.approx(np.mean([r["frac_held"][late].mean() for r in refs]))
    assert row["held_all"] == pytest.approx(np.mean([r["frac_held"].mean() for r in refs]))
    diffs = [
        np.mean(a["search_mass"][late].mean(axis=1) - r["unheld_agent"][late].mean(axis=1))
        for a, r in zip(trials, [*refs, _reference(trials[2], SPE, PERIOD)], strict=True)
    ]
    assert row["map_trials"] == 3
    assert row["diff_agent"] == pytest.approx(np.mean(diffs), rel=1e-5)
    fleet = [
        np.mean(a["search_map"][late].sum(axis=(1, 2)) - r["unheld_fleet"][late])
        for a, r in zip(trials, [*refs, _reference(trials[2], SPE, PERIOD)], strict=True)
    ]
    assert row["diff_fleet"] == pytest.approx(np.mean(fleet), rel=1e-5)
    # the fractions of the empty trial are nan and are left out of each epoch's mean
    mean, half = finite_mean_ci95(metrics_series(ms, 6)["held"])
    np.testing.assert_allclose(mean, np.mean([r["frac_held"] for r in refs], axis=0))
    assert np.isfinite(half).all()


def _results_dir(root, policies):
    """A results directory of hand-made trials: ``{policy: [with_map, ...]}``."""
    sc = builtin("parking")
    sc = dataclasses.replace(
        sc, sim=dataclasses.replace(sc.sim, epochs=6, steps_per_epoch=SPE, dt=0.5)
    )
    ident = {"config_hash": sc.config_hash(), "seed": 0, "config": sc.to_dict()}
    (root / "config.json").write_text(json.dumps(ident))
    for p, maps in policies.items():
        (root / "trials" / p).mkdir(parents=True)
        for k, with_map in enumerate(maps):
            a = _trial(k, n=sc.n_agents, K=sc.num_targets, with_map=with_map)
            np.savez(root / "trials" / p / f"{k:05d}.npz", **a)
    return load_results(root, verify=False)


def test_report_tables_with_and_without_a_map(tmp_path):
    from jaxmtt.experiments.report import report_markdown

    (tmp_path / "a").mkdir()
    res = _results_dir(tmp_path / "a", {"base": [False, False], "greedy": [True, True]})
    assert res.scenario.sim.period == 1.0 and res.scenario.sim.steps_per_epoch == SPE
    lines = search_markdown(res, after=2.0)
    text = "\n".join(lines)
    assert "| policy | trials | median time to first detection |" in text
    rows = [ln for ln in lines if ln.startswith("| base |") or ln.startswith("| greedy |")]
    assert len(rows) == 3  # both in the discovery table, only greedy in the calibration table
    # the median over the 2 trials x 4 targets (targets 0, 2 found at 2 s and 5 s, 1 never, 3
    # never exists): the median of (2, 2, 5, 5, inf, inf) with period 1 s
    assert rows[0].split(" | ")[2] == "5 s"
    assert "Search-map calibration" in text and rows[2].startswith("| greedy | 2 |")
    assert "Search and discovery" in report_markdown(res)
    (tmp_path / "b").mkdir()
    res = _results_dir(tmp_path / "b", {"base": [False]})
    text = "\n".join(search_markdown(res))
    assert "calibration" not in text and "| base | 1 |" in text


def test_held_and_calibration_figures_draw_the_series(tmp_path):
    from jaxmtt.plots.figures import save_figure
    from jaxmtt.plots.search_figures import calibration_figure, held_figure

    ms = [trial_search_metrics(_trial(seed), SPE, PERIOD) for seed in range(3)]
    t = PERIOD * np.arange(1, 7)
    series = {
        "base": metrics_series(ms, 6),
        "greedy": metrics_series([trial_search_metrics(_trial(0, with_map=False), SPE, PERIOD)], 6),
    }
    fig = held_figure(series, t, handoff=(1.0, 2.0))
    held_ax, found_ax = fig.axes
    (line,) = [ln for ln in held_ax.get_lines() if ln.get_gid() == "held-base"]
    np.testing.assert_allclose(line.get_ydata(), np.mean([m.frac_held for m in ms], axis=0))
    (line,) = [ln for ln in found_ax.get_lines() if ln.get_gid() == "found-greedy"]
    np.testing.assert_allclose(line.get_ydata(), ms[0].frac_found)
    assert [p.name for p in save_figure(fig, tmp_path / "held", ("png",), dpi=40)] == ["held.png"]
    fig = calibration_figure(series, t)
    agent_ax, fleet_ax = fig.axes
    gids = {ln.get_gid() for ln in agent_ax.get_lines()}
    assert {"mass_agent-base", "unheld_agent-base"} <= gids and "mass_agent-greedy" not in gids
    (line,) = [ln for ln in fleet_ax.get_lines() if ln.get_gid() == "mass_fleet-base"]
    np.testing.assert_allclose(line.get_ydata(), np.mean([m.mass_fleet for m in ms], axis=0))
    assert save_figure(fig, tmp_path / "cal", ("png",), dpi=40)[0].stat().st_size > 1000
    with pytest.raises(ValueError, match="no trial has a search map"):
        calibration_figure({"greedy": series["greedy"]}, t)


def test_search_snapshots_figure_on_a_hand_made_trial(tmp_path):
    from jaxmtt.plots.figures import save_figure
    from jaxmtt.plots.search_figures import search_snapshots_figure

    a = _trial(0)
    extent, fov = (-10.0, 130.0, -20.0, 120.0), [20.0, 30.0]
    fig = search_snapshots_figure(a, extent=extent, fov=fov, steps_per_epoch=SPE, period=PERIOD)
    maps = [ax for ax in fig.axes if ax.get_images()]
    assert len(maps) == 4  # 4 epochs spread from the first to the last: 0, 2, 3, 5
    for ax, e in zip(maps, (0, 2, 3, 5), strict=True):
        (img,) = [im for im in ax.get_images() if isinstance(im, AxesImage)]
        assert img.get_gid() == f"search-map-{e}"
        np.testing.assert_array_equal(img.get_array(), a["search_map"][e])
        assert tuple(img.get_extent()) == extent and img.origin == "lower"
        s = (e + 1) * SPE
        for i in range(2):
            (sq,) = [p for p in ax.patches if p.get_gid() == f"fov-{i}-{e}"]
            assert isinstance(sq, Rectangle) and sq.get_width() == sq.get_height() == fov[i]
            np.testing.assert_allclose(sq.get_xy(), a["agent_pos"][s, i] - fov[i] / 2)
            (tr,) = [ln for ln in ax.get_lines() if ln.get_gid() == f"track-{i}-{e}"]
            ok = a["tracks_status"][e, i] == CONF
            np.testing.assert_array_equal(tr.get_xdata(), a["tracks_mean"][e, i, ok, 0])
        (truth,) = [ln for ln in ax.get_lines() if ln.get_gid() == f"truth-{e}"]
        assert len(truth.get_xdata()) == int(a["truth_exists"][s].sum())
    assert save_figure(fig, tmp_path / "snap", ("png",), dpi=40)[0].stat().st_size > 1000
    fig = search_snapshots_figure(
        a, extent=extent, fov=fov, steps_per_epoch=SPE, period=PERIOD, epochs=[1]
    )
    assert len([ax for ax in fig.axes if ax.get_images()]) == 1
    with pytest.raises(ValueError, match="lack search_map"):
        search_snapshots_figure(
            _trial(0, with_map=False), extent=extent, fov=fov, steps_per_epoch=SPE, period=PERIOD
        )
    with pytest.raises(ValueError, match="epochs"):
        search_snapshots_figure(
            a, extent=extent, fov=fov, steps_per_epoch=SPE, period=PERIOD, epochs=[6]
        )
