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

The entry-level closed forms are written here once, elementwise and broadcastable, for both the
matrix code and the planner's fused Q kernel (``jaxmtt.planning.fused``, which holds every matrix
entry as its own array): :func:`speed_scale` (the speed clip), :func:`ncv_predict_mean_entries`
and :func:`ncv_predict_cov_entries` (the NCV prediction ``F x`` and ``F P F^T + Q``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np

from jaxmtt.types import AgentState
from jaxmtt.utils.linalg import Mat2, Sym2, Sym4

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
    return jnp.stack(ncv_predict_mean_entries(*(x[..., k] for k in range(4)), dt), axis=-1)


def ncv_predict_mean_entries(
    x: Float[Array, "..."],
    y: Float[Array, "..."],
    vx: Float[Array, "..."],
    vy: Float[Array, "..."],
    dt: float | Float[Array, ""],
) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """``F x`` of the NCV model entry-wise: ``(x + dt vx, y + dt vy, vx, vy)`` (broadcasting)."""
    return x + dt * vx, y + dt * vy, vx, vy


def ncv_predict_cov_entries(
    p: Sym4,
    dt: float | Float[Array, ""],
    q_xx: float | Float[Array, ""],
    q_xv: float | Float[Array, ""],
    q_vv: float | Float[Array, ""],
) -> Sym4:
    """``F P F^T + Q`` of the NCV model entry-wise (:class:`~jaxmtt.utils.linalg.Sym4`).

    ``F = [[I, dt I], [0, I]]``; ``Q``'s isotropic blocks are given by their entries ``q_xx =
    Q[0, 0]``, ``q_xv = Q[0, 2]``, ``q_vv = Q[2, 2]`` (of :func:`ncv_matrices`). Used by the
    fused Q kernel; the matrix form is ``jaxmtt.filters.kalman.predict`` with ``ncv_matrices``.
    """
    pp, pv, vv = p.pp, p.pv, p.vv
    t2 = dt * dt
    new_pp = Sym2(
        pp.a + 2 * dt * pv.a + t2 * vv.a + q_xx,
        pp.b + dt * (pv.b + pv.c) + t2 * vv.b,
        pp.d + 2 * dt * pv.d + t2 * vv.d + q_xx,
    )
    new_pv = Mat2(
        pv.a + dt * vv.a + q_xv, pv.b + dt * vv.b, pv.c + dt * vv.b, pv.d + dt * vv.d + q_xv
    )
    new_vv = Sym2(vv.a + q_vv, vv.b, vv.d + q_vv)
    return Sym4(new_pp, new_pv, new_vv)


def speed_scale(
    speed: Float[Array, "..."], v_max: Float[Array, "..."] | float
) -> Float[Array, "..."]:
    """The factor that clips a command of norm ``speed`` to ``v_max`` (1 when not faster).

    ``v_max / speed`` above ``v_max``, else 1 (broadcasting). The one rule of :func:`clip_speed`
    and of the fused Q kernel's imagined moves (each computes the norm in its own layout).
    """
    return jnp.where(speed > v_max, v_max / jnp.where(speed > 0, speed, 1.0), 1.0)


def clip_speed(u: Float[Array, "2"], v_max: Float[Array, ""] | float) -> Float[Array, "2"]:
    """Scale a velocity command down to norm ``v_max`` if it is faster (direction kept)."""
    return u * speed_scale(jnp.sqrt(jnp.sum(u * u)), v_max)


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
