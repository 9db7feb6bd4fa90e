"""Tests of jaxmtt.planning.de: Differential Evolution (ask/tell, lax.scan driver, polar actions).

Unit tests of the pieces (settings, donor indices, mutation, crossover, bounds, selection, polar
helpers) run eagerly under ``jax.disable_jit()`` on tiny shapes. The optimisation runs are marked
``@pytest.mark.jitted`` and run one compiled, cached runner per (settings, D): the benchmark
problem is picked by a traced index (``lax.switch``), so that the three functions of one dimension
share a compilation.

Benchmarks (box ``[-5.12, 5.12]^D``, float32, 5 seeds each, every seed must pass):

====================  ===========================================  ===================
problem               budget ``P x (G + 1)`` (settings)            tolerance
====================  ===========================================  ===================
2-D (all four)        40 x 151 = 6,040 (F 0.8, CR 0.9)             see ``TOL``
6-D sphere, Rosen.,   60 x 601 = 36,060 (F 0.8, CR 0.9)            see ``TOL``
corner sphere
6-D Rastrigin         60 x 401 = 24,060 (F 0.5, CR 0.2)            see ``TOL``
====================  ===========================================  ===================

Checked beforehand on 40-200 seeds per case (both bounds modes): no failure. Rastrigin needs a
low CR in 6-D (it is separable); with F 0.8, CR 0.9 the 6-D median stays near 5 after 36,000
evaluations, for scipy as for us.
"""

from __future__ import annotations

import functools
import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.optimize import differential_evolution

from jaxmtt.config import PlannerConfig
from jaxmtt.planning import de
from jaxmtt.planning.de import DESettings, DEState

B = 5.12  # half-width of the benchmark box
SEEDS = (0, 1, 2, 3, 4)
# Eager (disable_jit) tests use one shape, P = 8 and D = 4: every new shape of a PRNG draw costs
# about a second of compilation even eagerly.
P, D = 8, 4

# --------------------------------------------------------------------------------------------
# benchmark problems, written once for numpy (scipy) and jax.numpy (ours): x [..., D] -> [...]
# --------------------------------------------------------------------------------------------


def sphere(x, xp=jnp):
    return xp.sum(x * x, axis=-1)


def rosenbrock(x, xp=jnp):
    return xp.sum(100.0 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1.0 - x[..., :-1]) ** 2, axis=-1)


def rastrigin(x, xp=jnp):
    return 10.0 * x.shape[-1] + xp.sum(x * x - 10.0 * xp.cos(2.0 * math.pi * x), axis=-1)


def corner(x, xp=jnp):
    """Sphere centred on the upper corner of the box: the optimum lies on every bound."""
    return xp.sum((x - B) ** 2, axis=-1)


PROBLEMS = {"sphere": sphere, "rosenbrock": rosenbrock, "rastrigin": rastrigin, "corner": corner}
NAMES = tuple(PROBLEMS)
OPTIMUM = {"sphere": 0.0, "rosenbrock": 1.0, "rastrigin": 0.0, "corner": B}
# (tolerance on f - f*, tolerance on max |x - x*|)
TOL = {
    "sphere": (1e-10, 1e-4),
    "rosenbrock": (1e-6, 1e-2),
    "rastrigin": (1e-4, 1e-3),
    "corner": (1e-10, 1e-5),
}

S2 = DESettings(population=40, generations=150)
S6 = DESettings(population=60, generations=600)
S6_RASTRIGIN = DESettings(population=60, generations=400, F=0.5, CR=0.2)
CASES = [
    (2, "sphere", S2),
    (2, "rosenbrock", S2),
    (2, "rastrigin", S2),
    (2, "corner", S2),
    (6, "sphere", S6),
    (6, "rosenbrock", S6),
    (6, "rastrigin", S6_RASTRIGIN),
    (6, "corner", S6),
]


def box(d, dtype=jnp.float32):
    return -B * jnp.ones(d, dtype), B * jnp.ones(d, dtype)


@functools.cache
def runner(settings: DESettings, d: int):
    """Compiled ``(key, problem index) -> (final, history)`` for one (settings, D)."""
    lower, upper = box(d)
    fns = [PROBLEMS[n] for n in NAMES]

    def run(key, which):
        fn = lambda pop: jax.lax.switch(which, fns, pop)  # noqa: E731
        return de.minimize_with_history(key, fn, lower, upper, settings)

    return jax.jit(run)


@functools.cache
def results(d: int, name: str, settings: DESettings):
    """Final states and histories (as numpy) of the 5 seeded runs of one case."""
    run = runner(settings, d)
    out = [run(jax.random.key(s), NAMES.index(name)) for s in SEEDS]
    return [jax.tree.map(np.asarray, o) for o in out]


def scipy_de(name, d, settings, generations, seed):
    fn = PROBLEMS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "vectorized overrides updating" notice
        res = differential_evolution(
            lambda x: fn(x.T, np),  # vectorized: x is [D, S]
            [(-B, B)] * d,
            strategy="rand1bin",
            maxiter=generations,
            popsize=settings.population // d,  # scipy's P = popsize * D
            mutation=settings.F,
            recombination=settings.CR,
            polish=False,
            init="random",
            tol=0.0,
            atol=0.0,
            seed=seed,
            vectorized=True,  # whole-population calls, hence updating="deferred" like ours
            updating="deferred",
        )
    assert res.population.shape[0] == settings.population
    return float(res.fun)


# --------------------------------------------------------------------------------------------
# settings
# --------------------------------------------------------------------------------------------


def test_settings_defaults_and_hashable():
    s = DESettings()
    assert (s.population, s.generations, s.F, s.CR) == (16, 10, 0.8, 0.9)  # the planner's
    p = PlannerConfig()
    assert (s.population, s.generations, s.F, s.CR) == (
        p.population,
        p.generations,
        p.de_f,
        p.de_cr,
    )
    assert (s.strategy, s.bounds_mode, s.dither) == ("rand1bin", "reflect", None)
    assert hash(s) == hash(DESettings(F=0.8)) and s == DESettings(F=0.8)
    assert isinstance(DESettings(F=1).F, float)
    assert DESettings(population=np.int64(16)) == DESettings(population=16)
    assert type(DESettings(population=np.int64(16)).population) is int
    assert DESettings(dither=[0.5, 1]).dither == (0.5, 1.0)
    assert DESettings(population=4, generations=0, F=2.0, CR=0.0).CR == 0.0
    with pytest.raises(AttributeError):
        s.F = 0.5  # frozen


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("population", 3),
        ("population", 32.0),
        ("population", True),
        ("generations", -1),
        ("generations", 2.5),
        ("F", 0.0),
        ("F", 2.5),
        ("F", float("nan")),
        ("F", "0.8"),
        ("CR", -0.1),
        ("CR", 1.5),
        ("strategy", "rand2bin"),
        ("bounds_mode", "wrap"),
        ("dither", (1.0, 0.5)),
        ("dither", (0.0, 1.0)),
        ("dither", (0.5, 2.5)),
        ("dither", (0.5,)),
        ("dither", 0.5),
    ],
)
def test_settings_bad_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"DESettings\.{field} = .* is not allowed"):
        DESettings(**{field: value})


# --------------------------------------------------------------------------------------------
# the pieces
# --------------------------------------------------------------------------------------------


def test_distinct_others_are_distinct_and_uniform():
    p, k = 6, 3
    u = np.random.default_rng(0).random((400, p, p - 1), dtype=np.float32)
    draws = np.asarray(jax.vmap(lambda uu: de._distinct_others(uu, k))(u))  # [400, P, k]
    assert draws.min() >= 0 and draws.max() < p
    rows = np.arange(p)[None, :, None]
    assert not np.any(draws == rows), "a donor equals its own row"
    srt = np.sort(draws, axis=-1)
    assert np.all(np.diff(srt, axis=-1) > 0), "donors are not distinct"
    # each position j of the triple is uniform over the P - 1 other rows: 400 / 5 = 80 expected
    for i in range(p):
        for j in range(k):
            counts = np.bincount(draws[:, i, j], minlength=p)
            assert counts[i] == 0
            others = np.delete(counts, i)
            chi2 = np.sum((others - 80.0) ** 2 / 80.0)
            assert chi2 < 25.0  # 4 dof: p < 1e-4


def test_apply_bounds_reflect_and_clip():
    lo = jnp.array([0.0, 0.0, 0.0, 0.0, -1.0])
    hi = jnp.array([1.0, 1.0, 1.0, 1.0, -1.0])  # last coordinate fixed by equal bounds
    x = jnp.array([[-0.25, 1.25, 0.5, 3.5, 7.0], [-1.5, 1.0, 0.0, -7.0, -2.0]])
    r = de._apply_bounds(x, lo, hi, "reflect")
    np.testing.assert_allclose(r, [[0.25, 0.75, 0.5, 0.0, -1.0], [1.0, 1.0, 0.0, 1.0, -1.0]])
    c = de._apply_bounds(x, lo, hi, "clip")
    np.testing.assert_allclose(c, [[0.0, 1.0, 0.5, 1.0, -1.0], [0.0, 1.0, 0.0, 0.0, -1.0]])


_finite = st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=False, width=32)


@hsettings(max_examples=60, deadline=None, database=None)
@given(
    x=hnp.arrays(np.float32, (P, D), elements=_finite),
    a=hnp.arrays(np.float32, (D,), elements=st.floats(-100, 100, allow_subnormal=False, width=32)),
    w=hnp.arrays(np.float32, (D,), elements=st.floats(0, 100, allow_subnormal=False, width=32)),
)
def test_apply_bounds_property(x, a, w):
    lo, hi = a, (a + w).astype(np.float32)
    for mode in de.BOUNDS_MODES:
        y = np.asarray(de._apply_bounds(jnp.asarray(x), jnp.asarray(lo), jnp.asarray(hi), mode))
        assert np.all((y >= lo) & (y <= hi))
        inside = (x >= lo) & (x <= hi)
        np.testing.assert_array_equal(y[inside], x[inside])  # in-bounds values untouched
    # a violation by less than the width is mirrored exactly (up to float32 rounding)
    y = np.asarray(de._apply_bounds(jnp.asarray(x), jnp.asarray(lo), jnp.asarray(hi), "reflect"))
    below = (x < lo) & (lo - x.astype(np.float64) <= w)
    mirrored = 2.0 * np.broadcast_to(lo, x.shape).astype(np.float64) - x
    np.testing.assert_allclose(y[below], mirrored[below], rtol=1e-5, atol=1e-4)


def _state(pop, fit=None):
    pop = jnp.asarray(pop, jnp.float32)
    fit = jnp.arange(pop.shape[0], dtype=jnp.float32) if fit is None else fit
    return de.init_state(pop, fit)


@pytest.mark.parametrize("strategy", de.STRATEGIES)
@pytest.mark.parametrize("mode", de.BOUNDS_MODES)
def test_ask_stays_in_bounds_on_extreme_populations(strategy, mode):
    lo = jnp.array([-1.0, 0.0, 2.0, 0.0])
    hi = jnp.array([1.0, 10.0, 2.0, 2.0 * math.pi])  # third coordinate: lo == hi
    # members on the corners of the box: F = 2, CR = 1 sends the mutants far outside
    rng = np.random.default_rng(0)
    corners = np.where(rng.random((8, 4)) < 0.5, np.asarray(lo), np.asarray(hi))
    s = DESettings(population=8, F=2.0, CR=1.0, strategy=strategy, bounds_mode=mode)
    state = _state(corners)
    for i in range(5):
        trial = de.ask(jax.random.key(i), state, lo, hi, s)
        assert trial.shape == (8, 4) and trial.dtype == lo.dtype
        assert np.all(np.asarray(trial) >= np.asarray(lo))
        assert np.all(np.asarray(trial) <= np.asarray(hi))
        assert np.all(np.asarray(trial)[:, 2] == 2.0)


def _solve_mutation(trial_row, base, others, pop):
    """The F with trial_row = base + F (x_a - x_b) for some ordered pair of ``others``."""
    found = []
    for a in others:
        for b in others:
            if a == b:
                continue
            dvec = pop[a] - pop[b]
            f = float(np.dot(trial_row - base, dvec) / np.dot(dvec, dvec))
            if np.allclose(base + f * dvec, trial_row, atol=1e-5):
                found.append(f)
    return found


@pytest.mark.parametrize("dither", [None, (0.3, 0.6)])
def test_ask_mutation_rand1(dither):
    """CR = 1, interior points: trial_i = x_r1 + F (x_r2 - x_r3), r1, r2, r3 distinct, != i."""
    pop = np.random.default_rng(3).uniform(0.0, 1.0, (P, D)).astype(np.float32)
    lo, hi = jnp.full(D, -10.0), jnp.full(D, 10.0)
    s = DESettings(population=P, F=0.45, CR=1.0, dither=dither)
    f_lo, f_hi = dither if dither else (0.45, 0.45)
    per_generation = []
    for k in range(3):
        trial = np.asarray(de.ask(jax.random.key(k), _state(pop), lo, hi, s))
        rows = []
        for i in range(P):
            others = [j for j in range(P) if j != i]
            cands = []
            for r1 in others:
                cands += _solve_mutation(trial[i], pop[r1], [j for j in others if j != r1], pop)
            rows.append([f for f in cands if f_lo - 1e-5 <= f <= f_hi + 1e-5])
            assert rows[-1], f"trial {i} is not x_r1 + F (x_r2 - x_r3) with F in [{f_lo}, {f_hi}]"
        # one F shared by all members of the generation
        shared = [f for f in rows[0] if all(any(abs(f - g) < 1e-4 for g in r) for r in rows[1:])]
        assert shared
        per_generation.append(shared[0])
    if dither is None:
        np.testing.assert_allclose(per_generation, 0.45, atol=1e-5)
    else:  # a fresh F each generation
        assert len({round(f, 4) for f in per_generation}) == 3


def test_ask_mutation_best1():
    pop = np.random.default_rng(4).uniform(0.0, 1.0, (P, D)).astype(np.float32)
    fit = jnp.array([3.0, 1.0, 0.0, 2.0, 5.0, 6.0, 7.0, 8.0])  # member 2 is the best
    lo, hi = jnp.full(D, -10.0), jnp.full(D, 10.0)
    s = DESettings(population=P, F=0.7, CR=1.0, strategy="best1bin")
    state = _state(pop, fit)
    np.testing.assert_array_equal(state.best_x, pop[2])
    trial = np.asarray(de.ask(jax.random.key(3), state, lo, hi, s))
    for i in range(P):
        others = [j for j in range(P) if j != i]
        found = _solve_mutation(trial[i], pop[2], others, pop)
        assert any(abs(f - 0.7) < 1e-5 for f in found), (i, found)


def test_ask_crossover_cr0_changes_exactly_one_coordinate():
    rng = np.random.default_rng(1)
    pop = rng.uniform(0.2, 0.8, (P, D)).astype(np.float32)
    lo, hi = jnp.zeros(D), jnp.ones(D)
    s = DESettings(population=P, F=0.1, CR=0.0)
    changed = np.zeros(D, int)
    for k in range(6):
        trial = np.asarray(de.ask(jax.random.key(k), _state(pop), lo, hi, s))
        diff = trial != pop
        assert np.all(diff.sum(axis=1) == 1)  # only j_rand
        changed += diff.sum(axis=0)
    assert np.all(changed > 0)  # j_rand visits every coordinate


def test_ask_crossover_cr1_changes_everything():
    rng = np.random.default_rng(2)
    pop = rng.uniform(0.2, 0.8, (P, D)).astype(np.float32)
    s = DESettings(population=P, F=0.1, CR=1.0)
    trial = np.asarray(de.ask(jax.random.key(0), _state(pop), jnp.zeros(D), jnp.ones(D), s))
    assert np.all(trial != pop)


def test_tell_greedy_selection_ties_nan_and_elitism():
    pop = jnp.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    state = de.init_state(pop, jnp.array([4.0, 1.0, jnp.nan, 2.0]))
    assert state.fitness[2] == jnp.inf and state.best_f == 1.0 and int(state.generation) == 0
    np.testing.assert_array_equal(state.best_x, [1.0, 1.0])
    trial = -pop - 1.0
    new = de.tell(state, trial, jnp.array([5.0, 1.0, 7.0, jnp.nan]), DESettings(population=4))
    # worse: kept; tie: trial accepted; finite beats inf; NaN never accepted
    np.testing.assert_array_equal(new.fitness, [4.0, 1.0, 7.0, 2.0])
    np.testing.assert_array_equal(new.population, [[0, 0], [-2, -2], [-3, -3], [3, 3]])
    assert int(new.generation) == 1 and new.best_f == 1.0
    np.testing.assert_array_equal(new.best_x, [1.0, 1.0])  # a tie does not move the best
    newer = de.tell(new, trial, jnp.array([0.5, 9.0, 9.0, 9.0]), DESettings(population=4))
    assert newer.best_f == 0.5
    np.testing.assert_array_equal(newer.best_x, [-1.0, -1.0])


def test_init_bounds_seeds_and_errors():
    lo, hi = jnp.array([0.0, -1.0, 5.0, 0.0]), jnp.array([1.0, 1.0, 5.0, 2.0 * math.pi])
    s = DESettings(population=P)
    pop = de.init(jax.random.key(0), lo, hi, s)
    assert pop.shape == (P, D) and pop.dtype == lo.dtype
    assert np.all((pop >= lo) & (pop <= hi)) and np.all(pop[:, 2] == 5.0)
    seeds = jnp.array([[0.5, 0.5, 5.0, 1.0], [3.0, -3.0, 5.0, 7.0]])
    pop2 = de.init(jax.random.key(0), lo, hi, s, seeds=seeds)
    np.testing.assert_array_equal(pop2[0], seeds[0])
    np.testing.assert_allclose(pop2[1], [1.0, -1.0, 5.0, 2.0 * math.pi])  # clipped into the box
    np.testing.assert_array_equal(pop2[2:], pop[2:])
    one = de.init(jax.random.key(0), lo, hi, s, seeds=seeds[0])  # a single seed [D]
    np.testing.assert_array_equal(one[0], seeds[0])
    with pytest.raises(ValueError, match="seeds"):
        de.init(jax.random.key(0), lo, hi, s, seeds=jnp.zeros((P + 1, D)))
    with pytest.raises(ValueError, match="seeds"):
        de.init(jax.random.key(0), lo, hi, s, seeds=jnp.zeros((2, D - 1)))
    with pytest.raises(ValueError, match="lower and upper"):
        de.init(jax.random.key(0), lo, hi[:2], s)
    ints = jax.eval_shape(
        lambda: de.init(jax.random.key(0), jnp.zeros(D, int), jnp.ones(D, int), s)
    )
    assert ints.dtype == jnp.result_type(float)  # the default float


def test_fitness_shape_is_checked():
    s = DESettings(population=P, generations=1)
    lo, hi = jnp.zeros(D), jnp.ones(D)
    with pytest.raises(ValueError, match="fitness must have shape"):
        jax.eval_shape(lambda: de.minimize(jax.random.key(0), lambda p: jnp.sum(p), lo, hi, s))


def test_dtype_follows_bounds_float32_and_float64(x64):
    s = DESettings(population=P, generations=2)
    for dt in (jnp.float32, jnp.float64):
        lo, hi = -jnp.ones(D, dt), jnp.ones(D, dt)
        st = jax.eval_shape(lambda lo=lo, hi=hi: de.minimize(jax.random.key(0), sphere, lo, hi, s))
        assert st.population.dtype == dt and st.fitness.dtype == dt and st.best_x.dtype == dt
        assert st.population.shape == (P, D) and st.generation.dtype == jnp.int32


def test_zero_generations_is_the_initial_population():
    s = DESettings(population=P, generations=0)
    lo, hi = box(D)
    st, hist = de.minimize_with_history(jax.random.key(4), sphere, lo, hi, s)
    assert int(st.generation) == 0 and hist.population.shape == (1, P, D)
    np.testing.assert_allclose(st.fitness, sphere(st.population))
    assert st.best_f == jnp.min(st.fitness)


# --------------------------------------------------------------------------------------------
# polar actions
# --------------------------------------------------------------------------------------------


def test_polar_bounds():
    lo, hi = de.polar_bounds(jnp.array([2.0, 3.0]), 2)
    np.testing.assert_array_equal(lo, [0, 0, 0, 0])
    np.testing.assert_allclose(hi, [2.0, 2 * math.pi, 3.0, 2 * math.pi])
    lo, hi = de.polar_bounds(5.0, 2)
    assert lo.shape == hi.shape == (4,) and hi.dtype == jnp.result_type(float)
    np.testing.assert_allclose(hi[0::2], 5.0)
    _, hi = de.polar_bounds(5, 2)
    assert jnp.issubdtype(hi.dtype, jnp.floating)
    lo, hi = de.polar_bounds(jnp.array([2.0, 3.0]), 2, heading_center=jnp.array([0.0, 1.0]))
    np.testing.assert_allclose(lo, [0, -math.pi, 0, 1 - math.pi], rtol=1e-6)
    np.testing.assert_allclose(hi, [2, math.pi, 3, 1 + math.pi], rtol=1e-6)


def test_polar_velocity_round_trip():
    x = jnp.array([1.0, 0.0, 2.0, 0.5 * math.pi, 3.0, 1.5 * math.pi, 0.0, 1.0])
    v = de.polar_to_velocity(x)
    np.testing.assert_allclose(v, [[1, 0], [0, 2], [0, -3], [0, 0]], atol=1e-6)
    back = de.velocity_to_polar(v)
    np.testing.assert_allclose(back, [1, 0, 2, 0.5 * math.pi, 3, 1.5 * math.pi, 0, 0], atol=1e-6)
    # batch axes, heading range and round trip on random velocities
    rng = np.random.default_rng(0)
    vs = jnp.asarray(rng.normal(size=(8, 4, 2)), jnp.float32)
    xs = de.velocity_to_polar(vs)
    assert xs.shape == (8, 8)
    h = np.asarray(xs[:, 1::2])
    assert np.all((h >= 0) & (h < 2 * math.pi))
    np.testing.assert_allclose(de.polar_to_velocity(xs), vs, atol=1e-5)
    # zero speed -> heading 0; a tiny negative angle does not round up to 2 pi in float32
    edge = de.velocity_to_polar(jnp.array([[0.0, 0.0], [1.0, -1e-9], [-1.0, 0.0], [-1.0, -0.0]]))
    assert np.all(np.asarray(edge[1::2]) < np.float32(2 * math.pi))
    np.testing.assert_allclose(edge[0::2], [0, 1, 1, 1], atol=1e-6)
    # headings 0, -1e-9 (0 in float32, 2 pi - 1e-9 in float64), pi, pi
    dh = (np.asarray(edge[1::2], np.float64) - [0, 0, math.pi, math.pi] + math.pi) % (2 * math.pi)
    np.testing.assert_allclose(dh - math.pi, 0.0, atol=1e-6)
    # a heading range centred on c: [c - pi, c + pi)
    c = jnp.array([0.0, 3.0, -2.0, 10.0])
    xc = de.velocity_to_polar(vs, heading_center=c)
    hc = np.asarray(xc[:, 1::2])
    assert np.all((hc >= np.asarray(c) - np.float32(math.pi)) & (hc < np.asarray(c) + math.pi))
    np.testing.assert_allclose(de.polar_to_velocity(xc), vs, atol=1e-5)
    np.testing.assert_allclose(xc[:, 0::2], xs[:, 0::2])
    zc = de.velocity_to_polar(jnp.zeros((4, 2)), heading_center=c)
    np.testing.assert_array_equal(zc, [0, 0, 0, 3, 0, -2, 0, 10])  # zero speed: heading c
    with pytest.raises(ValueError):
        de.polar_to_velocity(jnp.zeros(3))
    with pytest.raises(ValueError):
        de.velocity_to_polar(jnp.zeros((2, 3)))


# --------------------------------------------------------------------------------------------
# optimisation runs (compiled)
# --------------------------------------------------------------------------------------------


# Every case with reflection (the default); the clip mode on the four 2-D cases (each extra
# (settings, D) pair is a compilation of ~2 s on a 2-core machine; the 6-D clip runs passed the
# same tolerances on 50 seeds offline).
BENCH = [(d, n, s, "reflect") for d, n, s in CASES] + [
    (d, n, s, "clip") for d, n, s in CASES if d == 2
]


@pytest.mark.jitted
@pytest.mark.parametrize(
    ("d", "name", "settings", "mode"), BENCH, ids=[f"{n}-{d}d-{m}" for d, n, _, m in BENCH]
)
def test_benchmark_minimum_found_in_bounds_monotone(d, name, settings, mode):
    settings = DESettings(**{**settings.__dict__, "bounds_mode": mode})
    lower, upper = np.asarray(box(d)[0]), np.asarray(box(d)[1])
    f_tol, x_tol = TOL[name]
    x_star = np.full(d, OPTIMUM[name], np.float32)
    for seed, (final, hist) in zip(SEEDS, results(d, name, settings), strict=True):
        g = settings.generations
        assert hist.population.shape == (g + 1, settings.population, d)
        assert int(final.generation) == g
        np.testing.assert_array_equal(final.population, hist.population[-1])
        # every member of every generation inside the box
        assert np.all(hist.population >= lower) and np.all(hist.population <= upper)
        # greedy selection: no member's fitness, hence not the best, ever increases
        assert np.all(np.diff(hist.fitness, axis=0) <= 0)
        assert np.all(np.diff(hist.best_f) <= 0)
        np.testing.assert_array_equal(hist.best_f, hist.fitness.min(axis=1))
        # best_f is the objective at best_x
        fn = PROBLEMS[name]
        np.testing.assert_allclose(
            fn(final.best_x[None], np)[0], final.best_f, rtol=1e-5, atol=1e-7
        )
        assert final.best_f <= f_tol, f"seed {seed}: f = {final.best_f:.3g} > {f_tol}"
        err = np.max(np.abs(final.best_x - x_star))
        assert err <= x_tol, f"seed {seed}: |x - x*| = {err:.3g} > {x_tol}"


SCIPY_FULL = [c for c in CASES if c[1] != "corner"]
SCIPY_SHORT = [
    (6, "sphere", S6, 100),
    (6, "rosenbrock", S6, 200),
    (6, "rastrigin", S6_RASTRIGIN, 100),
]


@pytest.mark.jitted
@pytest.mark.parametrize(
    ("d", "name", "settings"), SCIPY_FULL, ids=[f"{n}-{d}d" for d, n, _ in SCIPY_FULL]
)
def test_comparable_to_scipy_full_budget(d, name, settings):
    """Same P, G, F, CR, rand1bin: medians over 5 seeds, both converged (within 10x + 1e-6)."""
    ours = np.median([float(r[0].best_f) for r in results(d, name, settings)])
    ref = np.median([scipy_de(name, d, settings, settings.generations, s) for s in SEEDS])
    assert ours <= 10.0 * ref + 1e-6, (ours, ref)
    assert ref <= 10.0 * ours + 1e-6, (ours, ref)


@pytest.mark.jitted
@pytest.mark.parametrize(
    ("d", "name", "settings", "g"), SCIPY_SHORT, ids=[n for _, n, _, _ in SCIPY_SHORT]
)
def test_comparable_to_scipy_short_budget(d, name, settings, g):
    """After g generations (not converged), the medians over 5 seeds agree within a factor 5.

    Our value is the recorded state after generation g of the full run (the same budget as
    scipy's ``maxiter=g``). On 60 seeds the log10 ratio of medians of 5 stayed within +-0.61;
    over 400 seeds ours is about 1.25x scipy's on the 6-D sphere at g = 100 (scipy resamples an
    out-of-bounds coordinate uniformly, which favours centred optima; see docs/de.md).
    """
    ours = np.median([float(r[1].best_f[g]) for r in results(d, name, settings)])
    ref = np.median([scipy_de(name, d, settings, g, s) for s in SEEDS])
    assert ref > 1e-3  # the comparison is made before convergence
    assert abs(math.log10(ours / ref)) <= math.log10(5.0), (ours, ref)


def shifted_sphere(c):
    return lambda pop: jnp.sum((pop - c) ** 2, axis=-1)


@pytest.mark.jitted
def test_seed_at_optimum_is_best_from_generation_zero():
    c = jnp.array([0.3, -1.2, 2.5], jnp.float32)
    fn = shifted_sphere(c)
    lo, hi = box(3)
    s = DESettings(population=8, generations=10)
    run = jax.jit(lambda k, seeds: de.minimize_with_history(k, fn, lo, hi, s, seeds=seeds))
    seeds = jnp.stack([c, jnp.zeros(3, jnp.float32)])
    final, hist = run(jax.random.key(0), seeds)
    assert hist.best_f[0] == fn(c[None])[0] == 0.0
    np.testing.assert_array_equal(hist.population[0, :2], seeds)
    np.testing.assert_array_equal(hist.best_f, 0.0)
    np.testing.assert_array_equal(final.best_x, c)
    # with seeds away from the optimum, it is not hit exactly (and the seeds are still members)
    final2, hist2 = run(jax.random.key(0), seeds + 1.0)
    np.testing.assert_array_equal(hist2.population[0, :2], seeds + 1.0)
    assert final2.best_f > 0.0 and hist2.best_f[0] <= fn(seeds + 1.0).min()


@pytest.mark.jitted
def test_maximize_equals_minimize_of_negation():
    lo, hi = box(3)
    s = DESettings(population=10, generations=15)
    f = shifted_sphere(jnp.array([1.0, 2.0, -3.0]))
    both = jax.jit(
        lambda k: (de.maximize(k, lambda p: -f(p), lo, hi, s), de.minimize(k, f, lo, hi, s))
    )
    mx, mn = both(jax.random.key(5))
    np.testing.assert_array_equal(mx.population, mn.population)
    np.testing.assert_array_equal(mx.best_x, mn.best_x)
    np.testing.assert_array_equal(mx.fitness, -mn.fitness)
    assert mx.best_f == -mn.best_f
    assert mx.best_f == jnp.max(mx.fitness)
    assert int(mx.generation) == 15


@pytest.mark.jitted
def test_best1bin_with_dither_converges():
    """best/1/bin with scipy's default dither F ~ U(0.5, 1) per generation, 2-D budget."""
    s = DESettings(population=40, generations=150, strategy="best1bin", dither=(0.5, 1.0))
    run = runner(s, 2)
    for name in ("sphere", "rosenbrock", "corner"):
        f_tol, x_tol = TOL[name]
        for seed in SEEDS:
            final, hist = run(jax.random.key(seed), NAMES.index(name))
            assert np.all(np.diff(np.asarray(hist.best_f)) <= 0)
            assert np.all(np.asarray(hist.population) >= -B)
            assert np.all(np.asarray(hist.population) <= B)
            assert float(final.best_f) <= f_tol, (name, seed, float(final.best_f))
            assert np.max(np.abs(np.asarray(final.best_x) - OPTIMUM[name])) <= x_tol


@pytest.mark.jitted
def test_polar_one_agent_with_defaults():
    """One agent's action (the agent-by-agent planner's problem) with population 32, 20
    generations (the DE's defaults when the tolerances below were measured; the defaults are
    now the planner's 16 and 10, whose decisions the closed-loop tests cover).

    Reward ``-|v - v_target|^2``, seeded with the base action ``(0.5, 0)`` (heading 0). The
    heading box is ``[c - pi, c + pi]``: ``c = pi`` is the default box ``[0, 2 pi]``, ``c = 0``
    centres it on the base heading. Over 2 x 200 seeds per case the velocity error stayed below
    0.042 m/s (median 0.008); the test asks for 0.05. Targets next to the cut of the box do
    worse: headings +-0.07 rad in the default box reached 0.13 m/s (median 0.017) on 200 seeds,
    hence the centring option.
    """
    v_max = 3.0
    base = jnp.array([[0.5, 0.0]])

    def solve(key, target, center):
        lo, hi = de.polar_bounds(v_max, 1, heading_center=center)
        seeds = de.velocity_to_polar(base, heading_center=center)[None]

        def reward(pop):
            return -jnp.sum((de.polar_to_velocity(pop) - target) ** 2, axis=(-2, -1))

        settings = DESettings(population=32, generations=20)
        st = de.maximize(key, reward, lo, hi, settings, seeds=seeds)
        return st, reward(seeds)[0], lo, hi

    run = jax.jit(solve)
    cases = [
        ([[0.0, 3.0]], math.pi),  # full speed: on the speed bound
        ([[1.0, -1.0]], math.pi),
        ([[-2.9, 0.0]], math.pi),
        ([[1.5, -0.1]], 0.0),  # headings next to 0 / 2 pi, with the box centred on 0
        ([[1.5, 0.1]], 0.0),
        ([[0.0, 3.0]], 0.0),
    ]
    for target, center in cases:
        target = jnp.asarray(target)
        for seed in SEEDS:
            st, base_reward, lo, hi = run(jax.random.key(seed), target, center)
            assert st.best_f >= base_reward  # never worse than the base action
            v = de.polar_to_velocity(st.best_x)
            assert float(jnp.max(jnp.abs(v - target))) < 0.05, (seed, target, center, v)
            assert np.all(np.asarray(st.population) >= np.asarray(lo))
            assert np.all(np.asarray(st.population) <= np.asarray(hi))


@pytest.mark.jitted
def test_determinism_and_jit_equals_eager():
    lo, hi = box(D)
    s = DESettings(population=P, generations=3, dither=(0.5, 1.0))
    run = jax.jit(lambda k: de.minimize(k, rosenbrock, lo, hi, s))
    a, b = run(jax.random.key(9)), run(jax.random.key(9))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    c = run(jax.random.key(10))
    assert not np.array_equal(a.population, c.population)
    with jax.disable_jit():
        e = de.minimize(jax.random.key(9), rosenbrock, lo, hi, s)
        e2 = de.minimize(jax.random.key(9), rosenbrock, lo, hi, s)
    assert isinstance(e, DEState)
    for x, y in zip(e, e2, strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a, e, strict=True):  # equal up to float32 rounding of fused operations
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    assert int(a.generation) == int(e.generation) == 3


@pytest.mark.jitted
def test_fn_traced_once_and_initial_fitness_is_the_seeds_value():
    """The initial evaluation is step 0 of the generation scan: ``fn`` is traced once (the
    planner's Q kernel compiles once per DE), and ``maximize_with_initial`` reports ``fn`` of
    the initial population, the seed first."""
    traced = []

    def fn(pop):
        traced.append(pop.shape)
        return -jnp.sum((pop - 0.3) ** 2, axis=-1)

    lo, hi = jnp.zeros(2), jnp.ones(2)
    s = DESettings(population=8, generations=5)
    seed = jnp.array([[0.9, 0.1]])
    run = jax.jit(lambda k: de.maximize_with_initial(k, fn, lo, hi, s, seeds=seed))
    st, f0 = run(jax.random.key(3))
    assert len(traced) == 1
    pop0 = de.init(jax.random.split(jax.random.key(3), s.generations + 1)[0], lo, hi, s, seeds=seed)
    np.testing.assert_allclose(f0, fn(pop0), rtol=1e-6)
    assert float(f0[0]) == pytest.approx(float(fn(seed)[0]), rel=1e-6)
    assert float(st.best_f) >= float(jnp.max(f0))
