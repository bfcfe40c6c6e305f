"""Flat-earth NED rigid body with quaternion attitude, and its integrators.

The attitude quaternion q = (q0, q1, q2, q3) rotates NED into body axes (JSBSim's local
quaternion). Velocity and position are integrated in NED (the inertial frame of a flat,
non-rotating Earth); body rates in body axes.

Two integration schemes:

* ``jsbsim`` (default): JSBSim's defaults -- rectangular Euler for body rates and for the
  quaternion (then normalised), Adams-Bashforth 2 for velocity, Adams-Bashforth 3 for position,
  all from derivatives evaluated at the current state. The histories live in `Derivatives`.
* ``rk4``: classical Runge-Kutta over the whole state, inputs held over the step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

INTEGRATORS = ("jsbsim", "rk4")


@struct.dataclass
class RigidBody:
    position: jnp.ndarray  # (3,) NED [m]; altitude = -position[2]
    velocity: jnp.ndarray  # (3,) NED [m/s]
    quaternion: jnp.ndarray  # (4,) NED -> body, scalar first
    rates: jnp.ndarray  # (3,) body p, q, r [rad/s]


@struct.dataclass
class Derivatives:
    """Derivatives at the current state and the Adams-Bashforth histories."""

    acceleration: jnp.ndarray  # (3,) NED velocity derivative at the current state
    acceleration_prev: jnp.ndarray  # (3,) the one before (AB2)
    velocity_prev: jnp.ndarray  # (2, 3) the two previous position derivatives (AB3)
    quaternion_dot: jnp.ndarray  # (4,)
    rates_dot: jnp.ndarray  # (3,)


def ned_to_body(q: jnp.ndarray) -> jnp.ndarray:
    """Direction cosine matrix T_l2b of a unit quaternion (v_body = T @ v_ned)."""
    q0, q1, q2, q3 = q[0], q[1], q[2], q[3]
    return jnp.array([
        [q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3, 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)],
        [2 * (q1 * q2 - q0 * q3), q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3, 2 * (q2 * q3 + q0 * q1)],
        [2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3],
    ])


def euler_from_dcm(t: jnp.ndarray) -> jnp.ndarray:
    """(phi, theta, psi) [rad] of a NED -> body matrix, 3-2-1 convention, theta in [-pi/2, pi/2]."""
    phi = jnp.arctan2(t[1, 2], t[2, 2])
    theta = jnp.arcsin(jnp.clip(-t[0, 2], -1.0, 1.0))
    psi = jnp.arctan2(t[0, 1], t[0, 0])
    return jnp.stack([phi, theta, psi])


def euler_angles(q: jnp.ndarray) -> jnp.ndarray:
    return euler_from_dcm(ned_to_body(q))


def quaternion_from_euler(phi, theta, psi) -> jnp.ndarray:
    cr, sr = jnp.cos(phi / 2), jnp.sin(phi / 2)
    cp, sp = jnp.cos(theta / 2), jnp.sin(theta / 2)
    cy, sy = jnp.cos(psi / 2), jnp.sin(psi / 2)
    return jnp.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def quaternion_rate(q: jnp.ndarray, rates: jnp.ndarray) -> jnp.ndarray:
    """dq/dt = q (x) (0, omega) / 2 for body rates omega."""
    p, r_q, r = rates[0], rates[1], rates[2]
    return 0.5 * jnp.stack([
        -q[1] * p - q[2] * r_q - q[3] * r,
        q[0] * p - q[3] * r_q + q[2] * r,
        q[3] * p + q[0] * r_q - q[1] * r,
        -q[2] * p + q[1] * r_q + q[0] * r,
    ])


def rotational_acceleration(ixx, iyy, izz, j13, rates, moment) -> jnp.ndarray:
    """Euler's equations J w_dot = M - w x (J w) for J = [[ixx,0,j13],[0,iyy,0],[j13,0,izz]]."""
    p, q, r = rates[0], rates[1], rates[2]
    jw = jnp.stack([ixx * p + j13 * r, iyy * q, j13 * p + izz * r])
    rhs = moment - jnp.cross(rates, jw)
    det = ixx * izz - j13 * j13
    return jnp.stack([(izz * rhs[0] - j13 * rhs[2]) / det, rhs[1] / iyy,
                      (ixx * rhs[2] - j13 * rhs[0]) / det])


def fill_histories(acceleration, velocity, quaternion_dot, rates_dot) -> Derivatives:
    """Derivatives at an initial state, histories filled with them (JSBSim's start)."""
    return Derivatives(acceleration=acceleration, acceleration_prev=acceleration,
                       velocity_prev=jnp.stack([velocity, velocity]),
                       quaternion_dot=quaternion_dot, rates_dot=rates_dot)


def propagate_jsbsim(body: RigidBody, d: Derivatives, dt):
    """One step of JSBSim's default scheme. Returns the new body and the shifted histories."""
    v0, (v1, v2) = body.velocity, d.velocity_prev
    position = body.position + dt / 12.0 * (23.0 * v0 - 16.0 * v1 + 5.0 * v2)
    velocity = body.velocity + dt * (1.5 * d.acceleration - 0.5 * d.acceleration_prev)
    quaternion = body.quaternion + dt * d.quaternion_dot
    quaternion = quaternion / jnp.linalg.norm(quaternion)
    rates = body.rates + dt * d.rates_dot
    new_body = RigidBody(position=position, velocity=velocity, quaternion=quaternion, rates=rates)
    history = d.replace(acceleration_prev=d.acceleration, velocity_prev=jnp.stack([v0, v1]))
    return new_body, history


def propagate_rk4(body: RigidBody, derivative_fn, dt) -> RigidBody:
    """One RK4 step of ``derivative_fn(body) -> RigidBody of derivatives``; quaternion normalised."""
    def add(x, k, h):
        return jax.tree.map(lambda a, b: a + h * b, x, k)

    k1 = derivative_fn(body)
    k2 = derivative_fn(add(body, k1, dt / 2))
    k3 = derivative_fn(add(body, k2, dt / 2))
    k4 = derivative_fn(add(body, k3, dt))
    new = jax.tree.map(lambda x, a, b, c, e: x + dt / 6.0 * (a + 2 * b + 2 * c + e),
                       body, k1, k2, k3, k4)
    return new.replace(quaternion=new.quaternion / jnp.linalg.norm(new.quaternion))
