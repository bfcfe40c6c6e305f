"""Trim of the X8 (beyond the paper): steady flight at a given airspeed, bank and pitch.

Steady flight at constant (phi, theta) in still air is a steady, possibly climbing, turn: the
body rates are the yaw rate psi_dot seen in body axes, omega = psi_dot (-sin theta,
sin phi cos theta, cos phi cos theta), and the air-relative body velocity (u, v, w) is
constant. Its six equations, written on the simulator's own `simulator.derivatives_at`, are

    d(v_body)/dt = T a_ned - omega x v_body = 0   (3, force balance in the turning frame)
    d(omega)/dt = 0                               (3, moment balance)

in six unknowns: alpha, beta, psi_dot, the aileron and elevator positions [rad] and the
throttle. `trim` solves them by Newton's method with the exact Jacobian (`jax.jacfwd`). The
throttle is left free (it may leave [0, 1]: a steep dive at 60 km/h would need negative thrust);
``feasible`` says whether the trim lies within the actuators' ranges. `trimmed_state` turns a
trim into the `AttitudeEnv` state that holds it: filters at their steady values, the airspeed
PI's integral at the value that commands the trim throttle.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from x8jax.sim import simulator
from x8jax.sim.actuators import ActuatorState
from x8jax.sim.dynamics import RigidBody, fill_histories, ned_to_body, quaternion_from_euler
from x8jax.task.env import KMH, AttitudeEnv, EnvParams, EnvState
from x8jax.sim.params import X8Params
from x8jax.task.scenarios import fixed_target

UNKNOWNS = ("alpha", "beta", "yaw_rate", "aileron", "elevator", "throttle")


@struct.dataclass
class TrimPoint:
    """A trimmed steady flight: the condition asked for and the unknowns solved for."""

    airspeed: jnp.ndarray  # m/s
    phi: jnp.ndarray  # rad
    theta: jnp.ndarray  # rad
    alpha: jnp.ndarray  # rad
    beta: jnp.ndarray  # rad
    yaw_rate: jnp.ndarray  # psi_dot, rad/s
    surfaces: jnp.ndarray  # (2,) aileron, elevator positions [rad]
    throttle: jnp.ndarray  # throttle position (free: may leave [0, 1])
    residual: jnp.ndarray  # (6,) the trim equations at the solution (see `trim_residual`)

    def feasible(self, x8: X8Params):
        """Whether the surfaces lie within their clip and the throttle within [0, 1]."""
        return (jnp.all(jnp.abs(self.surfaces) <= x8.surface_limit)
                & (self.throttle >= 0.0) & (self.throttle <= 1.0))


def trim_body(airspeed, phi, theta, alpha, beta, yaw_rate, altitude) -> RigidBody:
    """The body state of the steady turn: heading north, still air."""
    zero = jnp.zeros_like(phi)
    quaternion = quaternion_from_euler(phi, theta, zero)
    v_body = airspeed * jnp.stack([jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta),
                                   jnp.sin(alpha) * jnp.cos(beta)])
    rates = yaw_rate * jnp.stack([-jnp.sin(theta), jnp.sin(phi) * jnp.cos(theta),
                                  jnp.cos(phi) * jnp.cos(theta)])
    return RigidBody(position=jnp.stack([zero, zero, -altitude * jnp.ones_like(phi)]),
                     velocity=ned_to_body(quaternion).T @ v_body, quaternion=quaternion,
                     rates=rates)


def steady_actuators(surfaces, throttle) -> ActuatorState:
    """The actuator chain at rest on ``surfaces`` (2,) [rad] and ``throttle``."""
    held = jnp.broadcast_to(surfaces, (2, 2))
    throttle = jnp.asarray(throttle, surfaces.dtype)
    return ActuatorState(surface_inputs=held, surface_filter=held, surface_limited=surfaces,
                         surfaces=surfaces, throttle_input=throttle, throttle=throttle)


def trim_residual(x8: X8Params, airspeed, phi, theta, unknowns, altitude, wind):
    """The six trim equations (`UNKNOWNS` order in ``unknowns``): body-axis acceleration in the
    turning frame divided by g, then the body angular accelerations [rad/s^2]."""
    alpha, beta, yaw_rate, aileron, elevator, throttle = (unknowns[i] for i in range(6))
    body = trim_body(airspeed, phi, theta, alpha, beta, yaw_rate, altitude)
    actuators = steady_actuators(jnp.stack([aileron, elevator]), throttle)
    rates_of_change, _ = simulator.derivatives_at(x8, body, actuators, wind)
    t = ned_to_body(body.quaternion)
    v_body = t @ body.velocity
    v_body_dot = t @ rates_of_change.velocity - jnp.cross(body.rates, v_body)
    return jnp.concatenate([v_body_dot / x8.gravity, rates_of_change.rates])


def trim(env_params: EnvParams, phi, theta, airspeed=None, iterations: int = 30) -> TrimPoint:
    """Trim for steady flight at bank ``phi`` and pitch ``theta`` [rad] and ``airspeed`` [m/s]
    (default: the airspeed PI's reference) at the episode's initial altitude.

    ``iterations`` Newton steps with the exact Jacobian (quadratic convergence: a converged
    residual is at round-off, ~1e-15 in float64). Jittable and vmappable over phi and theta."""
    if iterations < 1:
        raise ValueError(f"iterations must be at least 1, got {iterations}")
    dtype = jnp.zeros(()).dtype
    phi, theta = jnp.asarray(phi, dtype), jnp.asarray(theta, dtype)
    airspeed = jnp.asarray(env_params.airspeed_ref_kmh / KMH if airspeed is None else airspeed,
                           dtype)
    altitude = jnp.asarray(env_params.initial_altitude, dtype)
    wind = AttitudeEnv().reset(jax.random.PRNGKey(0), env_params)[1].sim.wind  # still air

    def residual(x):
        return trim_residual(env_params.x8, airspeed, phi, theta, x, altitude, wind)

    def newton(_, x):
        return x - jnp.linalg.solve(jax.jacfwd(residual)(x), residual(x))

    start = jnp.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.3], dtype)
    x = jax.lax.fori_loop(0, iterations, newton, start)
    return TrimPoint(airspeed=airspeed, phi=phi, theta=theta, alpha=x[0], beta=x[1],
                     yaw_rate=x[2], surfaces=x[3:5], throttle=x[5], residual=residual(x))


def trimmed_state(env_params: EnvParams, point: TrimPoint) -> EnvState:
    """The `AttitudeEnv` state flying ``point`` with its target at (phi, theta): actuator
    filters at rest, the derivative histories filled as at a JSBSim ``run_ic``, the airspeed
    PI's integral at the value that commands the trim throttle, no error integral."""
    target = jnp.stack([point.phi, point.theta])
    template = AttitudeEnv().reset(jax.random.PRNGKey(0), fixed_target(env_params, target))[1]
    body = trim_body(point.airspeed, point.phi, point.theta, point.alpha, point.beta,
                     point.yaw_rate, jnp.asarray(env_params.initial_altitude, target.dtype))
    actuators = steady_actuators(point.surfaces, point.throttle)
    d, air = simulator.derivatives_at(env_params.x8, body, actuators, template.sim.wind)
    sim = template.sim.replace(
        body=body, actuators=actuators, air=air,
        derivatives=fill_histories(d.velocity, body.velocity, d.quaternion, d.rates))
    speed_error = env_params.airspeed_ref_kmh - air.airspeed * KMH
    airspeed_integral = (point.throttle - env_params.trim_throttle
                         - env_params.airspeed_kp * speed_error) / env_params.airspeed_ki
    return template.replace(sim=sim, errors=jnp.zeros_like(target),
                            last_action=point.surfaces / env_params.x8.surface_gain,
                            airspeed_integral=airspeed_integral)
