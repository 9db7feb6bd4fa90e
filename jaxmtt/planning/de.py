"""Differential Evolution (Storn & Price 1997) with an ask/tell interface and a ``lax.scan`` driver.

Our own implementation, in the shape of evosax: the optimiser state is an explicit pytree
(:class:`DEState`), the static settings a frozen, hashable dataclass (:class:`DESettings`), and
every function is pure (the caller jits). The convention inside is **minimisation**;
:func:`maximize` negates the objective and negates the reported fitness back.

One generation, for every member ``i`` of the population ``x[P, D]`` (all rows at once):

* **mutation**, with ``r1, r2, r3`` distinct random indices, all ``!= i``:

  - ``"rand1bin"``: ``v_i = x_r1 + F (x_r2 - x_r3)``;
  - ``"best1bin"``: ``v_i = x_best + F (x_r1 - x_r2)``;

* **binomial crossover**: ``u_ij = v_ij`` if ``U_ij < CR`` or ``j == j_rand(i)``, else ``x_ij``
  (one coordinate ``j_rand`` drawn per member always comes from the mutant);
* **bounds**: a coordinate outside ``[lower_j, upper_j]`` is reflected about the violated bound,
  ``2 lower_j - u_ij`` or ``2 upper_j - u_ij``, and then clipped (a reflection can overshoot the
  other bound when the violation exceeds the width); ``bounds_mode = "clip"`` only clips;
* **selection** (greedy, one-to-one): ``x_i <- u_i`` if ``f(u_i) <= f(x_i)``.

Bounds must be finite (the initial population is uniform in the box). A NaN fitness counts as
``+inf`` (never selected over a finite one). Selection never loses the best member, so ``best_f``
is non-increasing over generations (elitism) and ``best_x`` is always a member of the population.

``fn`` maps a whole population ``f[P, D] -> f[P]`` in one call: the planner's population
evaluation is one compiled, vmapped Q-value call. :func:`minimize` uses
``P * (generations + 1)`` evaluations (the initial population, then one trial population per
generation).

The planner's actions are parameterised in polar form, ``(speed, heading)`` per agent, see
:func:`polar_bounds`, :func:`polar_to_velocity` and :func:`velocity_to_polar`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from jaxmtt.config.choices import DE_STRATEGIES
from jaxmtt.config.sections import PlannerConfig

if TYPE_CHECKING:
    from jaxtyping import Array, Float, Int

#: Mutation strategies (``planner.strategy``, defined once in :mod:`jaxmtt.config.choices`).
STRATEGIES = DE_STRATEGIES
BOUNDS_MODES = ("reflect", "clip")

__all__ = [
    "BOUNDS_MODES",
    "STRATEGIES",
    "DESettings",
    "DEState",
    "ask",
    "init",
    "init_state",
    "maximize",
    "maximize_with_initial",
    "minimize",
    "minimize_with_history",
    "planner_settings",
    "polar_bounds",
    "polar_to_velocity",
    "tell",
    "velocity_to_polar",
]


# ---------------------------------------------------------------------------------------------
# Settings and state
# ---------------------------------------------------------------------------------------------


def _is_int(value: object) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _is_real(value: object) -> bool:
    return (
        isinstance(value, numbers.Real)
        and not isinstance(value, bool)
        and math.isfinite(float(value))
    )


#: The planner's defaults are the DE's (one definition: ``planner.population`` and friends).
_PLANNER = PlannerConfig()


@dataclass(frozen=True)
class DESettings:
    """Static Differential Evolution settings (hashable: usable as a ``jax.jit`` static argument).

    The defaults are the planner's (:class:`jaxmtt.config.PlannerConfig`: population 16,
    10 generations, F 0.8, CR 0.9, rand1bin), so a DE built here and the planner's agree.

    Attributes:
        population: Population size ``P``, >= 4 (``rand1bin`` needs three members besides ``i``).
        generations: Number of generations, >= 0 (0: evaluate the initial population only).
        F: Differential weight, in (0, 2]. Ignored when ``dither`` is set.
        CR: Crossover probability, in [0, 1].
        strategy: ``"rand1bin"`` or ``"best1bin"``.
        bounds_mode: ``"reflect"`` (reflect about the violated bound, then clip) or ``"clip"``.
        dither: ``None`` (constant ``F``) or ``(lo, hi)`` with ``0 < lo <= hi <= 2``: a new ``F``
            drawn uniformly in ``[lo, hi)`` every generation, shared by all members (scipy's
            ``mutation=(lo, hi)``).

    Raises:
        ValueError: Naming the field, the value and the allowed range.
    """

    population: int = _PLANNER.population
    generations: int = _PLANNER.generations
    F: float = _PLANNER.de_f
    CR: float = _PLANNER.de_cr
    strategy: str = _PLANNER.strategy
    bounds_mode: str = "reflect"
    dither: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not _is_int(self.population) or self.population < 4:
            raise ValueError(
                f"DESettings.population = {self.population!r} is not allowed: "
                "an integer >= 4 is required"
            )
        object.__setattr__(self, "population", int(self.population))
        if not _is_int(self.generations) or self.generations < 0:
            raise ValueError(
                f"DESettings.generations = {self.generations!r} is not allowed: "
                "an integer >= 0 is required"
            )
        object.__setattr__(self, "generations", int(self.generations))
        # F and CR may be JAX arrays: a scenario's numbers passed as data (jaxmtt.numbers),
        # validated by the configuration. Settings holding arrays are not hashable (not static).
        if not isinstance(self.F, jax.Array):
            if not _is_real(self.F) or not 0.0 < self.F <= 2.0:
                raise ValueError(f"DESettings.F = {self.F!r} is not allowed: F must lie in (0, 2]")
            object.__setattr__(self, "F", float(self.F))
        if not isinstance(self.CR, jax.Array):
            if not _is_real(self.CR) or not 0.0 <= self.CR <= 1.0:
                raise ValueError(
                    f"DESettings.CR = {self.CR!r} is not allowed: CR must lie in [0, 1]"
                )
            object.__setattr__(self, "CR", float(self.CR))
        if self.strategy not in STRATEGIES:
            raise ValueError(
                f"DESettings.strategy = {self.strategy!r} is not allowed: "
                f"choose one of {list(STRATEGIES)}"
            )
        if self.bounds_mode not in BOUNDS_MODES:
            raise ValueError(
                f"DESettings.bounds_mode = {self.bounds_mode!r} is not allowed: "
                f"choose one of {list(BOUNDS_MODES)}"
            )
        if self.dither is not None:
            d = self.dither
            ok = (
                isinstance(d, tuple | list)
                and len(d) == 2
                and all(_is_real(v) for v in d)
                and 0.0 < d[0] <= d[1] <= 2.0
            )
            if not ok:
                raise ValueError(
                    f"DESettings.dither = {d!r} is not allowed: None or a pair (lo, hi) "
                    "with 0 < lo <= hi <= 2 is required"
                )
            object.__setattr__(self, "dither", (float(d[0]), float(d[1])))


class DEState(NamedTuple):
    """Differential Evolution state (a pytree of fixed-shape arrays).

    Attributes:
        population: Current members ``[P, D]``.
        fitness: Their objective values ``[P]`` (minimised; NaN stored as ``+inf``).
        best_x: Best member seen so far ``[D]``.
        best_f: Its objective value ``[]``.
        generation: Generations completed ``[]`` (0 after :func:`init_state`).
    """

    population: Float[Array, "P D"]
    fitness: Float[Array, " P"]
    best_x: Float[Array, " D"]
    best_f: Float[Array, ""]
    generation: Int[Array, ""]


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def planner_settings(planner, population: int, generations: int | None = None) -> DESettings:
    """The DE of a ``[planner]`` section at ``population`` members.

    ``planner`` is a :class:`jaxmtt.config.PlannerConfig` (its ``de_f``, ``de_cr``, ``strategy``
    and, unless ``generations`` is given, ``generations``): the one place the planner's DE
    settings are read, for the MCR and the NBO policies alike.
    """
    return DESettings(
        population=population,
        generations=planner.generations if generations is None else generations,
        F=planner.de_f,
        CR=planner.de_cr,
        strategy=planner.strategy,
    )


def _as_bounds(
    lower: Float[Array, " D"], upper: Float[Array, " D"]
) -> tuple[Float[Array, " D"], Float[Array, " D"]]:
    lower = jnp.asarray(lower)
    upper = jnp.asarray(upper)
    if lower.ndim != 1 or lower.shape != upper.shape:
        raise ValueError(
            f"lower and upper must be 1-D arrays of the same shape [D], got {lower.shape} and "
            f"{upper.shape}"
        )
    dtype = jnp.result_type(lower, upper)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return lower.astype(dtype), upper.astype(dtype)


def _clean_fitness(fitness: Float[Array, " P"], population: Float[Array, "P D"]) -> jax.Array:
    fitness = jnp.asarray(fitness)
    if fitness.shape != population.shape[:1]:
        raise ValueError(
            f"fitness must have shape [P] = {population.shape[:1]}, got {fitness.shape}"
        )
    if not jnp.issubdtype(fitness.dtype, jnp.floating):
        fitness = fitness.astype(population.dtype)
    return jnp.where(jnp.isnan(fitness), jnp.inf, fitness)


def _distinct_others(u: Float[Array, "P P-1"], k: int) -> Int[Array, "P k"]:
    """``k`` distinct random indices per row ``i``, all ``!= i``, uniformly without replacement.

    The ``k`` largest of the row's ``P - 1`` i.i.d. uniforms ``u`` index a uniformly random
    ``k``-subset of ``{0, ..., P - 2}`` in a uniformly random order; shifting ``j >= i`` to
    ``j + 1`` maps that set onto ``{0, ..., P - 1}`` minus ``{i}``.
    """
    _, j = jax.lax.top_k(u, k)
    i = jnp.arange(u.shape[0])[:, None]
    return j + (j >= i).astype(j.dtype)


def _apply_bounds(
    x: Float[Array, "P D"], lower: Float[Array, " D"], upper: Float[Array, " D"], mode: str
) -> Float[Array, "P D"]:
    if mode == "reflect":
        x = jnp.where(x < lower, 2.0 * lower - x, jnp.where(x > upper, 2.0 * upper - x, x))
    return jnp.clip(x, lower, upper)


# ---------------------------------------------------------------------------------------------
# Ask / tell
# ---------------------------------------------------------------------------------------------


def init(
    key: jax.Array,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: DESettings,
    *,
    seeds: Float[Array, "S D"] | None = None,
) -> Float[Array, "P D"]:
    """Initial population: uniform in the box, the first ``S`` members replaced by ``seeds``.

    Args:
        key: PRNG key.
        lower: Lower bounds ``[D]``.
        upper: Upper bounds ``[D]`` (``lower <= upper`` elementwise; equal bounds fix a
            coordinate).
        settings: DE settings (``population`` is used).
        seeds: Optional members ``[S, D]`` (``S <= P``, static), e.g. the base-policy action;
            they are clipped to the bounds.

    Returns:
        The population ``[P, D]``.

    Raises:
        ValueError: If the bounds or seeds have the wrong shape, or ``S > P``.
    """
    lower, upper = _as_bounds(lower, upper)
    p, d = settings.population, lower.shape[0]
    u = jax.random.uniform(key, (p, d), dtype=lower.dtype)
    pop = lower + u * (upper - lower)
    if seeds is not None:
        seeds = jnp.asarray(seeds, dtype=lower.dtype)
        if seeds.ndim == 1:
            seeds = seeds[None]
        if seeds.ndim != 2 or seeds.shape[1] != d or seeds.shape[0] > p:
            raise ValueError(
                f"seeds must have shape [S, D] with S <= population = {p} and D = {d}, "
                f"got {seeds.shape}"
            )
        pop = pop.at[: seeds.shape[0]].set(jnp.clip(seeds, lower, upper))
    return pop


def init_state(population: Float[Array, "P D"], fitness: Float[Array, " P"]) -> DEState:
    """The state of an evaluated initial population (generation 0).

    Args:
        population: Members ``[P, D]``.
        fitness: Their objective values ``[P]`` (minimised; NaN is treated as ``+inf``).

    Returns:
        The :class:`DEState`, with the best member tracked.
    """
    population = jnp.asarray(population)
    fitness = _clean_fitness(fitness, population)
    b = jnp.argmin(fitness)
    return DEState(
        population=population,
        fitness=fitness,
        best_x=population[b],
        best_f=fitness[b],
        generation=jnp.zeros((), jnp.int32),
    )


def ask(
    key: jax.Array,
    state: DEState,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: DESettings,
) -> Float[Array, "P D"]:
    """Trial population of one generation: mutation, binomial crossover, bounds.

    Args:
        key: PRNG key.
        state: Current state.
        lower: Lower bounds ``[D]``.
        upper: Upper bounds ``[D]``.
        settings: DE settings.

    Returns:
        The trial members ``[P, D]``, inside ``[lower, upper]``.
    """
    lower, upper = _as_bounds(lower, upper)
    x = state.population.astype(lower.dtype)
    p, d = x.shape
    # One draw for the whole generation (fewer PRNG kernels: faster to compile and to run):
    # columns [0, P-1) pick the donors, [P-1, P-1+D) the crossover, P-1+D the forced coordinate
    # j_rand and P+D (row 0) the dithered F.
    u = jax.random.uniform(key, (p, p + d + 1), dtype=x.dtype)
    if settings.dither is None:
        f = jnp.asarray(settings.F, x.dtype)
    else:
        lo, hi = settings.dither
        f = (lo + (hi - lo) * u[0, p + d]).astype(x.dtype)

    if settings.strategy == "rand1bin":
        r = _distinct_others(u[:, : p - 1], 3)
        mutant = x[r[:, 0]] + f * (x[r[:, 1]] - x[r[:, 2]])
    else:  # best1bin
        r = _distinct_others(u[:, : p - 1], 2)
        mutant = state.best_x.astype(x.dtype) + f * (x[r[:, 0]] - x[r[:, 1]])

    cross = u[:, p - 1 : p - 1 + d] < settings.CR
    j_rand = jnp.minimum(jnp.floor(u[:, p - 1 + d] * d).astype(jnp.int32), d - 1)
    cross = cross | (jnp.arange(d) == j_rand[:, None])
    trial = jnp.where(cross, mutant, x)
    return _apply_bounds(trial, lower, upper, settings.bounds_mode)


def tell(
    state: DEState,
    trial: Float[Array, "P D"],
    trial_fitness: Float[Array, " P"],
    settings: DESettings,
) -> DEState:
    """Greedy one-to-one selection (minimisation) and best-member tracking.

    Member ``i`` is replaced by trial ``i`` when ``trial_fitness[i] <= fitness[i]`` (ties accept
    the trial, which lets the population drift on plateaus, as in scipy). ``best_f`` never
    increases.

    Args:
        state: Current state.
        trial: Trial members ``[P, D]`` (from :func:`ask`).
        trial_fitness: Their objective values ``[P]`` (NaN is treated as ``+inf``).
        settings: DE settings (unused; kept for the ask/tell signature).

    Returns:
        The next state, ``generation + 1``.
    """
    del settings
    trial = jnp.asarray(trial, state.population.dtype)
    tf = _clean_fitness(trial_fitness, trial).astype(state.fitness.dtype)
    accept = tf <= state.fitness
    population = jnp.where(accept[:, None], trial, state.population)
    fitness = jnp.where(accept, tf, state.fitness)
    b = jnp.argmin(fitness)
    improved = fitness[b] < state.best_f
    return DEState(
        population=population,
        fitness=fitness,
        best_x=jnp.where(improved, population[b], state.best_x),
        best_f=jnp.where(improved, fitness[b], state.best_f),
        generation=state.generation + 1,
    )


# ---------------------------------------------------------------------------------------------
# Drivers
# ---------------------------------------------------------------------------------------------

PopulationFn = Callable[[jax.Array], jax.Array]


def _run(
    key: jax.Array,
    fn: PopulationFn,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: DESettings,
    seeds: Float[Array, "S D"] | None,
    record: bool,
) -> tuple[DEState, DEState | None, Float[Array, " P"]]:
    """The generations, and the initial population's evaluation, as ONE ``lax.scan``.

    Step 0 evaluates the initial population, step ``g >= 1`` generation ``g``, so ``fn`` (the
    planner's whole Q-value kernel) is traced and compiled once instead of twice. Step 0
    "tells" the initial population to a placeholder state whose fitness is ``+inf`` (every
    member is accepted, the best tracked as in :func:`init_state`), which gives exactly
    :func:`init_state`'s state. Returns ``(final, history or None, initial fitness)``.
    """
    lower, upper = _as_bounds(lower, upper)
    keys = jax.random.split(key, settings.generations + 1)
    pop = init(keys[0], lower, upper, settings, seeds=seeds)
    inf = jnp.full(pop.shape[:1], jnp.inf, pop.dtype)
    before = DEState(pop, inf, pop[0], inf[0], -jnp.ones((), jnp.int32))

    def step(state: DEState, xs) -> tuple[DEState, tuple]:
        g, k = xs
        trial = jnp.where(g == 0, pop, ask(k, state, lower, upper, settings))
        new = tell(state, trial, fn(trial), settings)
        return new, ((new if record else None), new.fitness)

    # keys[0] made the initial population; step 0's ``ask`` is discarded
    xs = (jnp.arange(settings.generations + 1), keys)
    state, (hist, fitness) = jax.lax.scan(step, before, xs)
    return state, hist, fitness[0]


def minimize(
    key: jax.Array,
    fn: PopulationFn,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: DESettings,
    *,
    seeds: Float[Array, "S D"] | None = None,
) -> DEState:
    """Minimise ``fn`` over the box ``[lower, upper]`` with ``settings.generations`` generations.

    The generations run in a ``lax.scan`` (static count); the caller jits, e.g.
    ``jax.jit(minimize, static_argnums=(1, 4))`` or a closure over ``fn`` and ``settings``.

    Args:
        key: PRNG key (split into ``generations + 1`` keys: initialisation, then one per
            generation).
        fn: Objective of a whole population, ``f[P, D] -> f[P]``, called once per generation
            plus once for the initial population: ``P * (generations + 1)`` evaluations.
        lower: Lower bounds ``[D]``.
        upper: Upper bounds ``[D]``.
        settings: DE settings.
        seeds: Optional initial members ``[S, D]`` (see :func:`init`).

    Returns:
        The final :class:`DEState`; ``best_x`` / ``best_f`` is the best point evaluated.
    """
    return _run(key, fn, lower, upper, settings, seeds, record=False)[0]


def minimize_with_history(
    key: jax.Array,
    fn: PopulationFn,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: DESettings,
    *,
    seeds: Float[Array, "S D"] | None = None,
) -> tuple[DEState, DEState]:
    """:func:`minimize`, also returning every generation's state (for diagnostics and tests).

    Returns:
        ``(final, history)``: the same final state as :func:`minimize` with the same key, and a
        :class:`DEState` whose leaves have a leading axis of ``generations + 1`` (index 0 is the
        initial population, index ``g`` the state after generation ``g``).
    """
    state, hist, _ = _run(key, fn, lower, upper, settings, seeds, record=True)
    assert hist is not None
    return state, hist


def maximize(
    key: jax.Array,
    fn: PopulationFn,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: DESettings,
    *,
    seeds: Float[Array, "S D"] | None = None,
) -> DEState:
    """Maximise ``fn``: :func:`minimize` of ``-fn``, with the fitness negated back.

    The returned state reports the **maximised** values: ``fitness`` is ``fn`` of each member and
    ``best_f = max fn``, attained at ``best_x`` (the same point as :func:`minimize` of ``-fn``
    with the same key). Because its fitness is in the maximisation sign, do not feed this state
    back into :func:`ask` / :func:`tell` (which minimise) without negating ``fitness`` and
    ``best_f`` again.

    Args:
        key: PRNG key.
        fn: Objective of a whole population, ``f[P, D] -> f[P]`` (maximised). A NaN value is
            never selected over a finite one (it is reported as ``-inf``).
        lower: Lower bounds ``[D]``.
        upper: Upper bounds ``[D]``.
        settings: DE settings.
        seeds: Optional initial members ``[S, D]``, e.g. the base-policy action.

    Returns:
        The final :class:`DEState`, in the maximisation sign.
    """
    return maximize_with_initial(key, fn, lower, upper, settings, seeds=seeds)[0]


def maximize_with_initial(
    key: jax.Array,
    fn: PopulationFn,
    lower: Float[Array, " D"],
    upper: Float[Array, " D"],
    settings: DESettings,
    *,
    seeds: Float[Array, "S D"] | None = None,
) -> tuple[DEState, Float[Array, " P"]]:
    """:func:`maximize`, also returning ``fn`` of the initial population (same evaluation).

    With ``seeds``, ``initial[:S]`` is the objective of the seeds (as clipped to the box): the
    planner's Q-value of the action it started from, without tracing ``fn`` a second time.

    Returns:
        ``(final, initial)``: the same state as :func:`maximize` with the same key, and the
        maximised objective of each initial member ``[P]`` (NaN reported as ``-inf``).
    """
    state, _, f0 = _run(key, lambda pop: -fn(pop), lower, upper, settings, seeds, record=False)
    return state._replace(fitness=-state.fitness, best_f=-state.best_f), -f0


# ---------------------------------------------------------------------------------------------
# Polar action parameterisation of the planner
# ---------------------------------------------------------------------------------------------


def polar_bounds(
    v_max: float | Float[Array, " n"],
    n: int,
    *,
    heading_center: float | Float[Array, " n"] | None = None,
) -> tuple[Float[Array, " 2*n"], Float[Array, " 2*n"]]:
    """Box of the polar action of ``n`` agents: ``x = [s_0, h_0, s_1, h_1, ...]``.

    Agent ``i``'s coordinates are ``x[2 i : 2 i + 2] = (speed, heading)`` with speed in
    ``[0, v_max_i]`` and heading in ``[0, 2 pi]`` (both ends are the same direction), or in
    ``[c_i - pi, c_i + pi]`` with ``heading_center = c``. The heading box is a cut through the
    circle, and DE is a little less accurate near the cut (docs/de.md): centring the box on the
    base-policy heading puts the cut opposite the likely optimum. Interleaving per agent lets the
    agent-by-agent planner vary one agent's slice.

    Args:
        v_max: Maximum speed, a scalar or one per agent ``[n]``.
        n: Number of agents (static).
        heading_center: Optional centre of the heading range (rad), a scalar or ``[n]``; may
            be traced (e.g. the base-policy heading of this epoch).

    Returns:
        ``(lower, upper)``, each ``[2 n]``.
    """
    v = jnp.broadcast_to(jnp.asarray(v_max), (n,))
    if not jnp.issubdtype(v.dtype, jnp.floating):
        v = v.astype(jnp.result_type(float))
    if heading_center is None:
        h_lo = jnp.zeros((n,), v.dtype)
        h_hi = jnp.full((n,), 2.0 * math.pi, v.dtype)
    else:
        c = jnp.broadcast_to(jnp.asarray(heading_center, v.dtype), (n,))
        h_lo, h_hi = c - math.pi, c + math.pi
    lower = jnp.stack([jnp.zeros((n,), v.dtype), h_lo], axis=-1)
    upper = jnp.stack([v, h_hi], axis=-1)
    return lower.reshape(2 * n), upper.reshape(2 * n)


def polar_to_velocity(x: Float[Array, "... 2*n"]) -> Float[Array, "... n 2"]:
    """Velocities from polar actions: ``v_i = s_i (cos h_i, sin h_i)``.

    Args:
        x: Polar actions ``[..., 2 n]`` (interleaved speed, heading; leading axes, e.g. a
            population, are kept).

    Returns:
        Velocities ``[..., n, 2]``.
    """
    x = jnp.asarray(x)
    if x.shape[-1] % 2:
        raise ValueError(f"polar actions need an even last axis [2 n], got shape {x.shape}")
    xs = x.reshape(*x.shape[:-1], x.shape[-1] // 2, 2)
    s, h = xs[..., 0], xs[..., 1]
    return jnp.stack([s * jnp.cos(h), s * jnp.sin(h)], axis=-1)


def velocity_to_polar(
    v: Float[Array, "... n 2"],
    *,
    heading_center: float | Float[Array, " n"] | None = None,
) -> Float[Array, "... 2*n"]:
    """Polar actions from velocities (inverse of :func:`polar_to_velocity`).

    The heading is ``atan2(v_y, v_x)`` wrapped to ``[0, 2 pi)``, or to ``[c - pi, c + pi)`` with
    ``heading_center = c`` (the box of :func:`polar_bounds` with the same centre). A zero
    velocity gets heading 0, or ``c``. The speed is not clipped to ``v_max`` (:func:`init` clips
    seeds to the bounds).

    Args:
        v: Velocities ``[..., n, 2]``.
        heading_center: Optional centre of the heading range (rad), a scalar or ``[n]``.

    Returns:
        Polar actions ``[..., 2 n]`` (interleaved speed, heading).
    """
    v = jnp.asarray(v)
    if not jnp.issubdtype(v.dtype, jnp.floating):
        v = v.astype(jnp.result_type(float))
    if v.ndim < 2 or v.shape[-1] != 2:
        raise ValueError(f"velocities must have shape [..., n, 2], got {v.shape}")
    vx, vy = v[..., 0], v[..., 1]
    r2 = vx * vx + vy * vy
    moving = r2 > 0
    speed = jnp.where(moving, jnp.sqrt(jnp.where(moving, r2, 1.0)), 0.0)
    two_pi = jnp.asarray(2.0 * math.pi, v.dtype)
    if heading_center is None:
        start = jnp.zeros((), v.dtype)
        rest = start
    else:
        c = jnp.broadcast_to(jnp.asarray(heading_center, v.dtype), v.shape[-2:-1])
        start, rest = c - jnp.asarray(math.pi, v.dtype), c
    h = jnp.arctan2(vy, jnp.where(moving, vx, 1.0))
    h = start + jnp.mod(h - start, two_pi)
    # float rounding can land exactly on the excluded end of the range: the same direction
    h = jnp.where(h >= start + two_pi, start, h)
    h = jnp.where(moving, h, rest).astype(v.dtype)
    out = jnp.stack([speed.astype(v.dtype), h], axis=-1)
    return out.reshape(*v.shape[:-2], 2 * v.shape[-2])
