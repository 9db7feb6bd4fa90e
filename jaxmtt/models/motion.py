"""Motion models: nearly-constant-velocity targets and holonomic UAVs.

Target state ``x = (x, y, vx, vy)``. The nearly-constant-velocity (NCV) model is the
continuous white-noise-acceleration model discretised over ``dt`` (Bar-Shalom, Li & Kirubarajan
2001, sec. 6.2.2; Stone Soup's ``ConstantVelocity`` with ``noise_diff_coeff = sigma_a**2``)::

    F = [[1, dt], [0, 1]] (x) I_2,     Q = sigma_a^2 [[dt^3/3, dt^2/2], [dt^2/2, dt]] (x) I_2

with the Kronecker products arranged for the ``(x, y, vx, vy)`` ordering. ``sigma_a**2`` is the
power spectral density of the acceleration noise (m^2 s^-3).

Agent state ``s = (x, y, theta, vx, vy)``: the control is the commanded velocity, clipped to
``v_max`` by its norm; the heading follows the velocity, ``theta = atan2(vy, vx)``, and is kept
unchanged while the agent hovers (zero speed).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from jaxmtt.types import AgentState

if TYPE_CHECKING:
    from jaxtyping import Array, Float

#: Position-measurement matrix ``H`` for the ``(x, y, vx, vy)`` state.
H_POS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def ncv_matrices(dt: float | Array, sigma_a: float | Array) -> tuple[Array, Array]:
    """Transition matrix ``F`` and process-noise covariance ``Q`` of the NCV model.

    Args:
        dt: Time step in seconds (> 0): a Python number, or an array (a scenario's number
            passed as data, :mod:`jaxmtt.numbers`; validated by the configuration).
        sigma_a: Acceleration-noise intensity (>= 0); ``sigma_a**2`` is its spectral density.

    Returns:
        ``(F, Q)`` of shape ``[4, 4]``: float64 numpy arrays for Python numbers, JAX arrays of
        the inputs' dtype otherwise (cast by the caller's dtype).

    Raises:
        ValueError: If a Python-number ``dt <= 0`` or ``sigma_a < 0``.
    """
    if _is_number(dt) and _is_number(sigma_a):
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        if not (np.isfinite(sigma_a) and sigma_a >= 0):
            raise ValueError(f"sigma_a must be a finite number >= 0, got {sigma_a!r}")
        xp = np
    elif isinstance(dt, bool) or isinstance(sigma_a, bool):
        raise ValueError(f"dt and sigma_a must be numbers, got {dt!r}, {sigma_a!r}")
    else:
        xp = jnp
    one, zero = xp.ones_like(dt), xp.zeros_like(dt)
    f1 = xp.stack([xp.stack([one, one * dt]), xp.stack([zero, one])])
    q1 = sigma_a**2 * xp.stack(
        [xp.stack([dt**3 / 3.0, dt**2 / 2.0]), xp.stack([dt**2 / 2.0, dt * one])]
    )
    # (pos, vel) blocks (x) I_2 with state order (x, y, vx, vy).
    return xp.kron(f1, xp.eye(2)), xp.kron(q1, xp.eye(2))


def ncv_predict_state(
    x: Float[Array, "... 4"], dt: float | Float[Array, ""]
) -> Float[Array, "... 4"]:
    """Noise-free NCV propagation ``x + dt * v`` (batched over leading axes)."""
    pos = x[..., :2] + dt * x[..., 2:]
    return jnp.concatenate([pos, x[..., 2:]], axis=-1)


def clip_speed(u: Float[Array, "2"], v_max: Float[Array, ""] | float) -> Float[Array, "2"]:
    """Scale a velocity command down to norm ``v_max`` if it is faster (direction kept)."""
    speed = jnp.sqrt(jnp.sum(u * u))
    scale = jnp.where(speed > v_max, v_max / jnp.where(speed > 0, speed, 1.0), 1.0)
    return u * scale


def agent_init(pos: Float[Array, "2"], theta: float | Float[Array, ""] = 0.0) -> AgentState:
    """A hovering agent at ``pos`` with heading ``theta``."""
    pos = jnp.asarray(pos)
    return AgentState(pos=pos, theta=jnp.asarray(theta, pos.dtype), vel=jnp.zeros_like(pos))


def agent_step(
    state: AgentState,
    control: Float[Array, "2"],
    v_max: Float[Array, ""] | float,
    dt: Float[Array, ""] | float,
) -> AgentState:
    """Holonomic kinematics: apply the (clipped) velocity command for ``dt`` seconds.

    Args:
        state: Current agent state.
        control: Commanded velocity ``(vx, vy)``; clipped to ``v_max`` by its norm.
        v_max: Maximum speed (m/s).
        dt: Duration of the step (s).

    Returns:
        The next state: ``pos + dt * u``, ``vel = u``, ``theta = atan2(uy, ux)`` when moving,
        unchanged when ``u = 0``.
    """
    u = clip_speed(jnp.asarray(control, state.pos.dtype), v_max)
    moving = jnp.sum(u * u) > 0
    theta = jnp.where(moving, jnp.arctan2(u[1], u[0]), state.theta)
    return AgentState(pos=state.pos + dt * u, theta=theta, vel=u)
