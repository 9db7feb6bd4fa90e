"""Circles as occluders and the random ``forest`` scenarios (issue 11, part 2).

Numerical checks run under ``jax.disable_jit()`` (conftest) against numpy brute force; the
Monte Carlo check of the map's law and the closed-loop check (one small compiled program: two
one-epoch trials of two trivial policies) are ``jitted``.
"""

import dataclasses
import math
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxmtt.config import ConfigError, ForestConfig, MapConfig, forest_capacity, poisson_tail
from jaxmtt.config.builtin_scenarios import FOREST_DENSITIES, FOREST_RADII, builtin
from jaxmtt.config.toml_io import (
    ScenarioError,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)
from jaxmtt.fleet import fleet_params
from jaxmtt.numbers import number_paths, split
from jaxmtt.world.forest import FOREST_TAG, forest_circles, forest_key, trial_forest_key
from jaxmtt.world.occlusion import in_circles, make_occlusion, occluded, occluded_batch

#: Circles with a padded row (r = 0 at (0, 0)) and one touching the origin-centred circle.
CIRCLES = np.array(
    [[0.0, 0.0, 5.0], [12.0, -3.0, 2.5], [0.0, 0.0, 0.0], [-7.0, 6.0, 1.0], [10.0, 0.0, 5.0]],
    np.float32,
)


def _brute(circles: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Point-in-closed-disc by a Python loop in float64 (radius <= 0: not a circle)."""
    out = np.zeros(len(pts), bool)
    for k, (px, py) in enumerate(pts.astype(np.float64)):
        for cx, cy, r in circles.astype(np.float64):
            if r > 0 and math.hypot(px - cx, py - cy) <= r:
                out[k] = True
    return out


def _points(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = rng.uniform([-12, -10], [18, 10], size=(293, 2))
    # exactly on circles (representable in float32: 3-4-5 triangles), at a padded row's centre,
    # just outside, and the touching point of two circles
    edge = [[3.0, 4.0], [-5.0, 0.0], [0.0, 5.0], [5.0, 0.0], [0.0, 0.0], [5.0, 5.01], [14.5, -3.0]]
    return np.concatenate([pts, np.asarray(edge)]).astype(np.float32)


def test_circle_occlusion_matches_brute_force():
    pts = _points()
    occ = make_occlusion(circles=CIRCLES[[0, 1, 3, 4]])  # the validated path: r > 0 only
    got = np.asarray(occluded_batch(occ, jnp.asarray(pts)))
    np.testing.assert_array_equal(got, _brute(CIRCLES, pts))
    # arrays with padding rows (the forest's layout): r = 0 never occludes, not even its centre
    padded = occ._replace(circles=jnp.asarray(CIRCLES))
    np.testing.assert_array_equal(np.asarray(occluded_batch(padded, jnp.asarray(pts))), got)
    assert bool(occluded(padded, jnp.asarray([3.0, 4.0])))  # on the circle: inside
    assert not bool(occluded(padded, jnp.asarray([3.0, 4.01])))
    assert not bool(occluded(occ._replace(circles=jnp.zeros((2, 3))), jnp.zeros(2)))
    # beside rectangles: the union
    both = make_occlusion([[-1.0, 1.0, 8.0, 9.0]], circles=CIRCLES[[0]])
    want = _brute(CIRCLES[[0]], pts) | (
        (pts[:, 0] >= -1) & (pts[:, 0] <= 1) & (pts[:, 1] >= 8) & (pts[:, 1] <= 9)
    )
    np.testing.assert_array_equal(np.asarray(occluded_batch(both, jnp.asarray(pts))), want)


def test_fused_visible_matches_brute_force():
    from jaxmtt.planning.fused import _visible

    pts = _points(1)
    occ = make_occlusion([[-1.0, 1.0, 8.0, 9.0]])._replace(circles=jnp.asarray(CIRCLES))
    yx = jnp.asarray(pts[:, 0]).reshape(6, -1)  # [T, B] like the kernel's layout
    yy = jnp.asarray(pts[:, 1]).reshape(6, -1)
    hidden = _brute(CIRCLES, pts) | (
        (pts[:, 0] >= -1) & (pts[:, 0] <= 1) & (pts[:, 1] >= 8) & (pts[:, 1] <= 9)
    )
    np.testing.assert_array_equal(np.asarray(_visible(occ, yx, yy)).ravel(), ~hidden)
    np.testing.assert_array_equal(
        np.asarray(in_circles(jnp.asarray(CIRCLES), yx, yy)).any(-1).ravel(), _brute(CIRCLES, pts)
    )


@pytest.mark.parametrize(
    ("circles", "text"),
    [
        ([[0, 0, 0]], "map.circles[0][2] = 0 is out of range: allowed (0.0, 1000000.0]"),
        ([[0, 0, -1.5]], "map.circles[0][2] = -1.5 is out of range: allowed (0.0"),
        ([[float("nan"), 0, 1]], "map.circles[0][0] must be a number in [-10000000.0"),
        ([[0, 0]], "map.circles[0] = [0, 0] must have 3 numbers [x, y, r], got 2"),
        ([[0, 0, 1]] * 10_001, "map.circles has 10001 circles: allowed at most 10000"),
    ],
)
def test_bad_circles_name_the_field_and_range(circles, text):
    with pytest.raises(ConfigError) as exc:
        MapConfig(circles=circles)
    assert text in str(exc.value)


@pytest.mark.parametrize(
    ("kw", "text"),
    [
        ({"radius": 0}, "map.forest.radius = 0 is out of range: allowed (0.0, 1000000.0]"),
        ({"density": -0.1}, "map.forest.density = -0.1 is out of range: allowed [0.0, 10.0]"),
        ({"count": "binomial"}, 'map.forest.count = "binomial" is not allowed: choose one of'),
        ({"capacity": 0}, "map.forest.capacity = 0 is out of range: allowed [1, 4096]"),
        (
            {"attempts": 100_000, "capacity": 101},
            "map.forest.attempts = 100000 times capacity = 101 is 10100000 proposals per map: "
            "allowed at most 10000000",
        ),
        ({"x_range": (5, -5)}, "map.forest.x_range = [5, -5]: need low < high"),
        (
            {"density": 0.005},
            "map.forest.capacity = 96 is too small: density = 0.005 over the canvas of 14000 m^2 "
            "gives 70 circles per map on average, and a Poisson count exceeds the capacity with "
            "probability 0.0013 (allowed at most 1e-06); allowed >= 113",
        ),
        (
            {"density": 0.008, "count": "fixed"},
            "map.forest.capacity = 96 is too small: density = 0.008 over the canvas of 14000 m^2 "
            'gives 112 circles per map on average (count = "fixed": always 112); allowed >= 112',
        ),
    ],
)
def test_bad_forest_settings_name_the_field_and_range(kw, text):
    with pytest.raises(ConfigError) as exc:
        MapConfig(forest=ForestConfig(**kw))
    assert text in str(exc.value)


def test_capacity_rule_and_builtin_grid():
    assert poisson_tail(42.0, 75) > 1e-6 >= poisson_tail(42.0, 76)
    assert forest_capacity(42.0, multiple=1) == 76 and forest_capacity(70.0) == 120
    names = [f"forest-r{r:g}-l{lam:g}" for r in FOREST_RADII for lam in FOREST_DENSITIES]
    assert names == [
        "forest-r1-l0.001",
        "forest-r1-l0.003",
        "forest-r1-l0.005",
        "forest-r5-l0.001",
        "forest-r5-l0.003",
        "forest-r5-l0.005",
    ]
    for n in names:
        f = builtin(n).map.forest
        assert poisson_tail(f.expected_count(builtin(n).map), f.capacity) <= 1e-6
    forest, parking = builtin("forest"), builtin("parking")
    assert forest.map.rects == () and forest.map.forest == ForestConfig()
    assert forest.map.forest.canvas(forest.map) == ((-40.0, 100.0), (-20.0, 80.0))
    same = ("agents", "truth", "sim", "tracker", "consensus", "planner", "target_sigma_a")
    assert all(getattr(forest, k) == getattr(parking, k) for k in same)
    assert dataclasses.replace(builtin("forest-r5-l0.003"), name="forest") == forest
    # parking's dictionary (and so its hash and its trial files) has no trace of the new fields
    assert set(parking.to_dict()["map"]) == {"x_range", "y_range", "rects", "polygons"}


def test_forest_numbers_are_data():
    forest = builtin("forest")
    paths = number_paths(forest)
    assert "map.forest.radius" in paths and "map.forest.density" in paths
    denser = dataclasses.replace(
        forest,
        map=dataclasses.replace(forest.map, forest=ForestConfig(radius=2.0, density=0.0035)),
    )
    assert split(denser)[0] == split(forest)[0]  # one compiled program for both
    bigger = dataclasses.replace(
        forest, map=dataclasses.replace(forest.map, forest=ForestConfig(capacity=128))
    )
    assert split(bigger)[0] != split(forest)[0]
    from jaxmtt.experiments.sweep import parse_sweep, shape_groups, sweep_points

    points = sweep_points(forest, parse_sweep(["map.forest.density=0.001,0.002"]))
    assert [p.scenario.map.forest.density for p in points] == [0.001, 0.002]
    assert shape_groups(points) == 1


#: A small forest for the compiled checks: 25 circles of radius 1 m on average over a 50 m square
#: (nowhere near jamming: every drawn circle is placed), 56 slots, 32 proposals per circle.
SMALL = ForestConfig(
    radius=1.0, density=0.01, x_range=(0.0, 50.0), y_range=(0.0, 50.0), capacity=56, attempts=32
)
SEED, N_MAPS = 5, 400


@pytest.fixture(scope="module")
def maps():
    """``N_MAPS`` maps of ``SMALL``, trials ``0 .. N_MAPS - 1`` of seed ``SEED`` (one compile)."""
    small = MapConfig(forest=SMALL)
    keys = jax.vmap(lambda t: trial_forest_key(SEED, t))(jnp.arange(N_MAPS))
    draw = jax.jit(jax.vmap(lambda k: forest_circles(k, small)))
    with jax.disable_jit(False):
        return np.asarray(draw(keys)), np.asarray(draw(keys))


@pytest.mark.jitted
def test_map_is_a_function_of_the_trial_key_and_differs_between_trials(maps):
    a, again = maps
    np.testing.assert_array_equal(a, again)
    assert a.shape == (N_MAPS, SMALL.capacity, 3)
    assert all(not np.array_equal(a[0], a[t]) for t in range(1, 20))
    assert FOREST_TAG != 0x7275  # apart from the per-trial truth's stream
    np.testing.assert_array_equal(
        trial_forest_key(SEED, 3), forest_key(jax.random.fold_in(jax.random.PRNGKey(SEED), 3))
    )
    placed = a[..., 2] > 0
    np.testing.assert_array_equal(a[placed][:, 2], 1.0)
    np.testing.assert_array_equal(a[~placed], 0.0)
    counts = placed.sum(-1)
    assert all(not placed[t, c:].any() for t, c in enumerate(counts))  # placed first, then empty


@pytest.mark.jitted
def test_non_overlap_and_poisson_count_monte_carlo(maps):
    """The count of ``N_MAPS`` maps has the mean and variance of Poisson(25) within 4 standard
    errors (SE of the mean sqrt(25/400) = 0.25; of the sample variance, for a Poisson law,
    sqrt((mu + 2 mu^2)/n) = 1.8); no two centres closer than 2r; centres inside the canvas."""
    a, _ = maps
    counts = (a[..., 2] > 0).sum(-1)
    mu, n = 25.0, len(counts)
    assert abs(counts.mean() - mu) <= 4 * math.sqrt(mu / n)
    assert abs(counts.var(ddof=1) - mu) <= 4 * math.sqrt((mu + 2 * mu**2) / n)
    for m, c in zip(a, counts, strict=True):
        xy = m[:c, :2].astype(np.float64)
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        assert np.all(d[np.triu_indices(c, 1)] >= 2.0 - 1e-4)
        assert np.all((xy >= 0.0) & (xy <= 50.0))


def test_fleet_params_takes_the_trial_map():
    sc = builtin("forest")
    with pytest.raises(ValueError, match="has a random forest"):
        fleet_params(sc)
    with pytest.raises(ValueError, match="has no map.forest"):
        fleet_params(builtin("parking"), map_circles=jnp.zeros((3, 3)))
    c = jnp.asarray(CIRCLES)
    occ = fleet_params(sc, map_circles=c).occ
    np.testing.assert_array_equal(np.asarray(occ.circles), CIRCLES)


def test_toml_round_trip_of_circles_and_forest(tmp_path):
    p = builtin("parking")
    s = dataclasses.replace(
        p,
        name="woods",
        map=dataclasses.replace(
            p.map,
            circles=((1.5, 2.0, 0.25), (-30.0, 70.0, 4.0)),
            forest=ForestConfig(
                radius=1.0, density=0.01, x_range=(0, 50), count="fixed", capacity=64, attempts=33
            ),
        ),
    )
    f = tmp_path / "woods.toml"
    f.write_text(scenario_to_toml(s, annotate=True))
    text = f.read_text()
    assert (
        "[map.forest]" in text
        and "circles = [" in text
        and "y_range" not in text.split("[map.forest]")[1].split("[[agents]]")[0]
    )
    assert load_scenario(f) == s
    assert scenario_from_dict(s.to_dict(resolved=False)) == s
    assert scenario_from_dict(s.to_dict()).config_hash() == s.config_hash()
    # resolved: the unset canvas is the map's; both spellings hash equally
    assert s.to_dict()["map"]["forest"]["y_range"] == [-20.0, 80.0]
    # a file over base "forest": [map.forest] merges key by key, add_circles appends
    g = tmp_path / "dense.toml"
    g.write_text(
        textwrap.dedent(
            """
            name = "dense"
            base = "forest"
            [map]
            add_circles = [[50, 30, 2]]
            [map.forest]
            radius = 1.0
            """
        )
    )
    d = load_scenario(g)
    assert d.map.circles == ((50.0, 30.0, 2.0),)
    assert d.map.forest == ForestConfig(radius=1.0)


def test_forest_file_errors_name_the_key(tmp_path):
    def load(body):
        f = tmp_path / "bad.toml"
        f.write_text('name = "b"\nbase = "forest"\n' + textwrap.dedent(body))
        with pytest.raises(ScenarioError) as exc:
            load_scenario(f)
        return str(exc.value)

    assert "map.forest.radius = -1 is out of range: allowed (0.0, 1000000.0]" in load(
        "[map.forest]\nradius = -1\n"
    )
    msg = load("[map.forest]\ndensity = 0.005\n")
    assert "map.forest.capacity (from base 'forest') = 96 is too small" in msg
    assert "allowed >= 113" in msg
    assert "unknown key 'radiu' in [map.forest] (did you mean 'radius'?)" in load(
        "[map.forest]\nradiu = 1\n"
    )
    assert "map.add_circles[0] = [1, 2]: expected an array of 3 numbers [x, y, r]" in load(
        "[map]\nadd_circles = [[1, 2]]\n"
    )


def test_dense_forest_warns(tmp_path):
    f = tmp_path / "dense.toml"
    f.write_text('name = "d"\nbase = "forest"\n[map.forest]\ndensity = 0.005\ncapacity = 128\n')
    with pytest.warns(UserWarning, match=r"density \* pi \* radius\^2 = 0.393 of the canvas"):
        load_scenario(f)


# ---------------------------------------------------------------------------------------------
# Closed loop: one small compiled program, two trivial policies, two trials
# ---------------------------------------------------------------------------------------------


def _policy(east):
    """Hover (``east = 0``) or fly east at the base-policy speed (``east = 1``): two decision
    functions chosen by data, so that one compiled trial serves both."""

    def decide(key, state, params):
        v = jnp.stack([params.v0, jnp.zeros_like(params.v0)], axis=-1)
        return jnp.where(east > 0, v, jnp.zeros_like(v))

    return decide


@pytest.fixture(scope="module")
def forest_trials():
    """The one compiled trial of this module: a 1-UAV, 1-target forest lot of 3 epochs, its
    numbers (:mod:`jaxmtt.numbers`) as arguments, so that the same program also runs a map
    whose one circle (count "fixed", radius 200 m) covers the whole lot."""
    from jaxmtt.numbers import fill
    from jaxmtt.sim.closed_loop import simulate, trial_compiler_options, trial_key
    from jaxmtt.world.truth import generate_truth, trial_truth_key

    sc = builtin("forest")
    sc = dataclasses.replace(
        sc,
        map=dataclasses.replace(sc.map, forest=dataclasses.replace(SMALL, count="fixed")),
        agents=sc.agents[:1],
        truth=dataclasses.replace(sc.truth, routes=sc.truth.routes[:1]),
        tracker=dataclasses.replace(sc.tracker, max_tracks=2, max_meas=2),
        consensus=dataclasses.replace(sc.consensus, iterations=0),
        sim=dataclasses.replace(sc.sim, epochs=3),
    )
    canopy = dataclasses.replace(
        sc,
        map=dataclasses.replace(
            sc.map, forest=dataclasses.replace(sc.map.forest, radius=200.0, density=0.0004)
        ),
    )
    shape, numbers = split(sc)
    assert split(canopy)[0] == shape
    n_steps, dt = sc.sim.n_steps, sc.sim.dt
    tkey = trial_truth_key(SEED, 0, sc.truth.truth_seed, sc.truth.per_trial)

    def run(k, east, nums):
        truth = generate_truth(tkey, sc.truth, sc.map, n_steps, dt)
        return simulate(k, fill(shape, nums), _policy(east), truth=truth)

    fn = jax.jit(run, compiler_options=trial_compiler_options("custom"))
    nums = [jnp.asarray(v, jnp.float32) for v in numbers]
    cover = [jnp.asarray(v, jnp.float32) for v in split(canopy)[1]]
    with jax.disable_jit(False):
        runs = {
            (t, east, what): jax.block_until_ready(fn(trial_key(SEED, t), east, v))
            for t, east, what, v in [
                (0, 0, "trees", nums),
                (0, 1, "trees", nums),
                (1, 0, "trees", nums),
                (0, 0, "canopy", cover),
            ]
        }
    return sc, runs


@pytest.mark.jitted
def test_closed_loop_map_is_the_same_for_every_policy_and_new_per_trial(forest_trials, maps):
    sc, runs = forest_trials
    hover, east = runs[0, 0, "trees"], runs[0, 1, "trees"]
    assert not np.array_equal(np.asarray(hover.agent_pos), np.asarray(east.agent_pos))
    np.testing.assert_array_equal(np.asarray(hover.map_circles), np.asarray(east.map_circles))
    other = np.asarray(runs[1, 0, "trees"].map_circles)
    assert not np.array_equal(np.asarray(hover.map_circles), other)
    # count = "fixed" (the authors' rule): always round(density * area) = 25 circles
    assert ((other[:, 2] > 0).sum(), other.shape) == (25, (SMALL.capacity, 3))
    # the documented key rule: the trial's map is forest_circles(trial_forest_key(seed, trial))
    # (the "fixed" count fills the first slots of the same placement as the Poisson draw)
    c = min(int((maps[0][1, :, 2] > 0).sum()), 25)
    np.testing.assert_allclose(other[:c], maps[0][1, :c], rtol=1e-6, atol=1e-5)


@pytest.mark.jitted
def test_closed_loop_sensing_sees_the_trials_map(forest_trials):
    """Under a canopy that covers the lot no camera sees the target: no track is ever
    confirmed; among the small trees the UAV confirms it."""
    _, runs = forest_trials
    assert int(np.max(np.asarray(runs[0, 0, "trees"].n_confirmed))) >= 1
    canopy = runs[0, 0, "canopy"]
    np.testing.assert_array_equal(np.asarray(canopy.n_confirmed), 0)
    assert (np.asarray(canopy.map_circles)[:, 2] > 0).sum() == 1


@pytest.mark.jitted
def test_trial_files_replay_and_figures_carry_the_trials_map(forest_trials):
    from jaxmtt.plots import scenario_figure, trial_figure
    from jaxmtt.sim.closed_loop import result_arrays
    from jaxmtt.sim.replay import trial_params

    sc, runs = forest_trials
    arrays = result_arrays(runs[1, 0, "trees"])
    assert arrays["map_circles"].shape == (SMALL.capacity, 3)
    occ = trial_params(sc, arrays).occ
    np.testing.assert_array_equal(np.asarray(occ.circles), arrays["map_circles"])
    placed = int((arrays["map_circles"][:, 2] > 0).sum())
    fig = trial_figure(sc, arrays)
    gids = [p.get_gid() or "" for p in fig.axes[0].patches]
    assert sum(g.startswith("forest-") for g in gids) == placed > 0
    fig = scenario_figure(
        sc, arrays["truth_pos"], arrays["truth_exists"], map_circles=arrays["map_circles"]
    )
    assert sum((p.get_gid() or "").startswith("forest-") for p in fig.axes[0].patches) == placed
    with pytest.raises(ValueError, match="lack map_circles"):
        trial_figure(sc, {k: v for k, v in arrays.items() if k != "map_circles"})
    # jaxmtt export's map.csv rows: the placed circles, numbered from 1
    from jaxmtt.experiments.export import MAP_COLUMNS, map_rows

    rows = map_rows("base", 1, arrays)
    assert len(rows) == placed and all(len(r) == len(MAP_COLUMNS) for r in rows)
    first = arrays["map_circles"][arrays["map_circles"][:, 2] > 0][0]
    assert rows[0][:3] == ["base", 1, 1]
    np.testing.assert_allclose([float(v) for v in rows[0][3:]], first, rtol=1e-6)
    assert map_rows("base", 1, {k: v for k, v in arrays.items() if k != "map_circles"}) == []


def test_fused_visible_equals_occluded_with_rects_and_polygons():
    """The fused kernel's visibility (``in_rect``, ``edge_crossing`` on ``[T, B]`` entries)
    equals ``occluded_batch`` (the same closed forms, vmapped) on rectangles, a non-convex
    polygon padded by its last vertex, and circles."""
    from jaxmtt.planning.fused import _visible

    pts = _points(2)
    notch = [[-8.0, -8.0], [8.0, -8.0], [8.0, 8.0], [0.0, 0.0], [-8.0, 8.0]]
    occ = make_occlusion(
        [[-1.0, 1.0, 8.0, 9.0], [10.0, 14.0, -6.0, -2.0]],
        polygons=[notch, [[9.0, 9.0], [15.0, 9.0], [12.0, 14.0]]],
        circles=CIRCLES[[0, 1]],
    )
    yx = jnp.asarray(pts[:, 0]).reshape(6, -1)
    yy = jnp.asarray(pts[:, 1]).reshape(6, -1)
    want = ~np.asarray(occluded_batch(occ, jnp.asarray(pts)))
    np.testing.assert_array_equal(np.asarray(_visible(occ, yx, yy)).ravel(), want)
    assert want.any() and not want.all()
