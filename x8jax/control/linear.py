"""The linear model of one `AttitudeEnv` frame at a trim point (beyond the paper).

The frame is the env's whole step: the airspeed PI and its throttle, the surface filters and
throttle lag, the rigid body, the error integrals. It is written in minimal coordinates, the
21 values of `STATE_NAMES` (the observable flight state, the actuator chain's memories, the
airspeed PI's integral and the two error integrals), so that every mode of (A, B) is a
physical one: heading and position are left out (in still air nothing depends on them but
the air density, through the altitude, which is held), and so is the quaternion's norm.

`full_state` rebuilds an env state from such a vector; its integrator histories are filled as
at a JSBSim ``run_ic`` (the derivatives at the state itself), so the model's frame is the env's
first step from that state. `frame` is one step in these coordinates, and `linearize` its
Jacobians by forward-mode differentiation: ``z' ~ frame(z*, u*) + A (z - z*) + B (u - u*)``.
Use float64 (``jax.enable_x64``) for a model meant to be exact to round-off.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from x8jax.sim import simulator
from x8jax.sim.actuators import ActuatorState, init_actuators, step_actuators
from x8jax.sim.dynamics import fill_histories, ned_to_body, quaternion_from_euler
from x8jax.task.env import KMH, AttitudeEnv, EnvParams, EnvState, airspeed_throttle

STATE_NAMES = ("phi", "theta", "p", "q", "r", "airspeed", "alpha", "beta",
               "aileron_input_1", "elevator_input_1", "aileron_input_2", "elevator_input_2",
               "aileron_filter_1", "elevator_filter_1", "aileron_filter_2", "elevator_filter_2",
               "throttle_input", "throttle", "airspeed_integral", "int_err_phi", "int_err_theta")
STATE_SIZE = len(STATE_NAMES)
ERROR_INTEGRALS = slice(19, 21)


@struct.dataclass
class LinearModel:
    """``z' = z_next + A (z - z) + B (u - u)`` about the trim state ``z`` and command ``u``;
    ``z_next`` is the frame's image of the trim itself (``z`` to O(dt^2) for a trimmed turn)."""

    a: jnp.ndarray  # (21, 21)
    b: jnp.ndarray  # (21, 2)
    z: jnp.ndarray  # (21,)
    u: jnp.ndarray  # (2,)
    z_next: jnp.ndarray  # (21,)


def reduced_state(state: EnvState) -> jnp.ndarray:
    """The `STATE_NAMES` vector of an env state."""
    sim = state.sim
    air, actuators = sim.air, sim.actuators
    return jnp.concatenate([
        simulator.attitude(sim)[:2], sim.body.rates,
        jnp.stack([air.airspeed, air.alpha, air.beta]),
        actuators.surface_inputs.reshape(-1), actuators.surface_filter.reshape(-1),
        jnp.stack([actuators.throttle_input, actuators.throttle, state.airspeed_integral]),
        state.error_integral])


def actuators_from(z, x8) -> ActuatorState:
    """The actuator chain of a `STATE_NAMES` vector (no rate limit reached: the limited output
    is the filter's, then clipped)."""
    filtered = z[12:16].reshape(2, 2)
    surfaces = jnp.clip(filtered[0], -x8.surface_limit, x8.surface_limit)
    return ActuatorState(surface_inputs=z[8:12].reshape(2, 2), surface_filter=filtered,
                         surface_limited=filtered[0], surfaces=surfaces, throttle_input=z[16],
                         throttle=z[17])


def full_state(env_params: EnvParams, z, reference: EnvState) -> EnvState:
    """The env state with the `STATE_NAMES` values ``z``; heading, position, wind, target and
    step count from ``reference``. The body velocity is the airspeed along (alpha, beta) plus
    the reference's wind; the integrator histories are filled from the state's derivatives."""
    sim = reference.sim
    psi = simulator.attitude(sim)[2]
    quaternion = quaternion_from_euler(z[0], z[1], psi)
    airspeed, alpha, beta = z[5], z[6], z[7]
    v_air = airspeed * jnp.stack([jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta),
                                  jnp.sin(alpha) * jnp.cos(beta)])
    body = sim.body.replace(quaternion=quaternion, rates=z[2:5],
                            velocity=ned_to_body(quaternion).T @ v_air + sim.wind.total_ned)
    actuators = actuators_from(z, env_params.x8)
    d, air = simulator.derivatives_at(env_params.x8, body, actuators, sim.wind)
    sim = sim.replace(body=body, actuators=actuators, air=air,
                      derivatives=fill_histories(d.velocity, body.velocity, d.quaternion,
                                                 d.rates))
    return reference.replace(sim=sim, errors=reference.target - z[:2],
                             airspeed_integral=z[18], error_integral=z[ERROR_INTEGRALS])


def frame(env_params: EnvParams, reference: EnvState, z, u, env: AttitudeEnv = AttitudeEnv()):
    """One env step from `full_state` ``z`` with command ``u`` (2,), as a `STATE_NAMES` vector."""
    state = full_state(env_params, z, reference)
    return reduced_state(env.step_env(jax.random.PRNGKey(0), state, u, env_params)[1])


def linearize(env_params: EnvParams, reference: EnvState, u=None) -> LinearModel:
    """(A, B) of `frame` at the state ``reference`` (e.g. `trim.trimmed_state`) and command
    ``u`` (default: the reference's last action, the trim command)."""
    u = reference.last_action if u is None else jnp.asarray(u, reference.last_action.dtype)
    z = reduced_state(reference)
    step = lambda z_, u_: frame(env_params, reference, z_, u_)
    a, b = jax.jacfwd(step, argnums=(0, 1))(z, u)
    return LinearModel(a=a, b=b, z=z, u=u, z_next=step(z, u))


def observed_state(obs, memory) -> jnp.ndarray:
    """The `STATE_NAMES` vector a controller knows: the flight state and error integrals from
    the observation (`x8jax.task.env.OBS_NAMES`), the actuator chain and the airspeed PI's integral
    from ``memory`` (`ControllerMemory`), which tracks them exactly from its own commands."""
    a = memory.actuators
    return jnp.concatenate([obs[0:2], obs[3:6], jnp.stack([obs[2] / KMH, obs[8], obs[9]]),
                            a.surface_inputs.reshape(-1), a.surface_filter.reshape(-1),
                            jnp.stack([a.throttle_input, a.throttle, memory.airspeed_integral]),
                            obs[12:14]])


@struct.dataclass
class ControllerMemory:
    """What a controller tracks of the plant from its own commands: the actuator chain (the
    env's filters, started at rest as at every reset) and the airspeed PI's integral."""

    actuators: ActuatorState
    airspeed_integral: jnp.ndarray


def initial_memory(dtype=None) -> ControllerMemory:
    """The memory at an episode start: the env's reset values."""
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    return ControllerMemory(actuators=init_actuators(dtype),
                            airspeed_integral=jnp.zeros((), dtype))


def remember(env_params: EnvParams, memory: ControllerMemory, obs, command) -> ControllerMemory:
    """The memory after the env flies ``command`` from observation ``obs``: the same airspeed PI
    and actuator step as `AttitudeEnv.step_env` (the command clipped as it clips it)."""
    throttle, integral = airspeed_throttle(env_params, obs[2] / KMH, memory.airspeed_integral)
    actuators = step_actuators(env_params.x8, memory.actuators, jnp.clip(command, -1.0, 1.0),
                               throttle, env_params.dt)
    return ControllerMemory(actuators=actuators, airspeed_integral=integral)
