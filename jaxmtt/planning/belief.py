"""Planning beliefs: Gaussian tracks, their Monte Carlo samples and propagation."""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxmtt.models.motion import ncv_matrices
from jaxmtt.types import CONFIRMED, TrackTable
from jaxmtt.utils.linalg import symmetrize

if TYPE_CHECKING:
    from jaxtyping import Array, Bool, Float

    from jaxmtt.config import Scenario
    from jaxmtt.fleet import FleetParams
    from jaxmtt.search.map import PlanWindow


class Belief(NamedTuple):
    """A set of Gaussian target tracks with a validity mask (one planner's picture).

    Attributes:
        mean: Track means ``[T, 4]``.
        cov: Track covariances ``[T, 4, 4]``.
        valid: Which slots hold a track ``[T]``.
    """

    mean: Float[Array, "T 4"]
    cov: Float[Array, "T 4 4"]
    valid: Bool[Array, " T"]


class PlanInputs(NamedTuple):
    """What a Q-value needs besides the candidates: the belief, the fleet and the world.

    Attributes:
        belief: The planning belief (Gaussian tracks).
        agent_pos: Current agent positions ``[n, 2]``.
        params: Fleet and world parameters.
        window: The cells of the planning agent's undetected-target map that the rollout
            imagines (:func:`jaxmtt.search.map.plan_window`), or ``None``: no map (the
            search term and ``planner.search = "map"`` need it).
    """

    belief: Belief
    agent_pos: Float[Array, "n 2"]
    params: FleetParams
    window: PlanWindow | None = None


def belief_from_table(table: TrackTable) -> Belief:
    """The CONFIRMED tracks of a (post-consensus) track table as a belief."""
    return Belief(mean=table.mean, cov=table.cov, valid=table.status == CONFIRMED)


def period_model(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """``(F, Q)`` of the target model over one control period ``dt * steps_per_epoch``."""
    return ncv_matrices(scenario.sim.period, scenario.target_sigma_a)


def rollout_steps(scenario: Scenario) -> tuple[int, float]:
    """``(m, h)``: imagined steps per control period and their length (s).

    ``planner.reward_every = "epoch"``: one step per control period (``m = 1``, ``h = tau``);
    ``"sensing_step"``: the sensing rate (``m = steps_per_epoch``, ``h = dt``).
    """
    sim = scenario.sim
    if scenario.planner.reward_every == "sensing_step":
        return sim.steps_per_epoch, sim.dt
    return 1, sim.period


def step_model(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """``(F, Q)`` of the target model over one imagined step (:func:`rollout_steps`)."""
    return ncv_matrices(rollout_steps(scenario)[1], scenario.target_sigma_a)


def sample_trajectories(
    key: Array,
    belief: Belief,
    n_samples: int,
    horizon: int,
    F: Float[Array, "4 4"],
    Q: Float[Array, "4 4"],
) -> Float[Array, "S N1 T 4"]:
    """Sample target trajectories from the belief over the horizon.

    ``x(0) ~ N(mean, cov)`` for every track and ``x(k+1) = F x(k) + w``, ``w ~ N(0, Q)``.
    Invalid slots are sampled too (from their filler Gaussians) and masked by the caller.

    Returns:
        Samples ``[S, N + 1, T, 4]`` (index 0 = the current time).
    """
    dtype = belief.mean.dtype
    F = jnp.asarray(F, dtype)
    T = belief.mean.shape[0]
    k0, kw = jax.random.split(key)
    L0 = jnp.linalg.cholesky(symmetrize(belief.cov) + 1e-9 * jnp.eye(4, dtype=dtype))
    LQ = jnp.linalg.cholesky(jnp.asarray(Q, dtype) + 1e-12 * jnp.eye(4, dtype=dtype))
    x0 = belief.mean + jnp.einsum(
        "tij,stj->sti", L0, jax.random.normal(k0, (n_samples, T, 4), dtype)
    )
    w = jnp.einsum("ij,kstj->ksti", LQ, jax.random.normal(kw, (horizon, n_samples, T, 4), dtype))

    def step(x, wk):
        x = x @ F.T + wk
        return x, x

    _, xs = jax.lax.scan(step, x0, w)  # [N, S, T, 4]
    return jnp.concatenate([x0[None], xs], axis=0).transpose(1, 0, 2, 3)
