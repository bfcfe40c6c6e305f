"""The X8 flight-dynamics frame, in JSBSim's order.

One `step` is one JSBSim ``run()``: integrate the state with the derivatives of the previous
frame, then winds, flight controls (actuators), air data, forces and the new derivatives. A
command written before a step therefore first moves the airframe one step later, exactly as in
the simulator behind the paper. `initialize` plays the part of JSBSim's ``run_ic``.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

from x8jax.sim import aero, atmosphere
from x8jax.sim.actuators import ActuatorState, init_actuators, step_actuators
from x8jax.sim.dynamics import (INTEGRATORS, Derivatives, RigidBody, euler_from_dcm, fill_histories,
                            ned_to_body, propagate_jsbsim, propagate_rk4, quaternion_from_euler,
                            quaternion_rate, rotational_acceleration)
from x8jax.sim.params import X8Params
from x8jax.sim.wind import (GustProfile, WindConfig, WindState, init_wind, step_gust,
                        step_turbulence, turbulence_to_frames)


TURBULENCE_AIRSPEEDS = ("true", "relative")


@dataclasses.dataclass(frozen=True)
class SimSwitches:
    """The simulator's static choices, compiled into the program.

    ``integrator``: "jsbsim" (JSBSim's schemes) or "rk4". ``turbulence`` and ``gusts``: whether
    their models run at all (a scenario without them skips the work). ``turbulence_airspeed``:
    the speed the Dryden filters scale with, "true" (the previous frame's true airspeed,
    turbulence included: JSBSim 1.1.13, which the paper ran) or "relative" (the new frame's
    speed relative to the steady wind and gust, turbulence excluded: JSBSim >= 1.2).
    """

    integrator: str = "jsbsim"
    turbulence: bool = True
    gusts: bool = True
    turbulence_airspeed: str = "true"

    def __post_init__(self):
        for name, allowed in (("integrator", INTEGRATORS),
                              ("turbulence_airspeed", TURBULENCE_AIRSPEEDS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; choose one of "
                                 f"{allowed}")


@struct.dataclass
class SimState:
    body: RigidBody
    derivatives: Derivatives
    actuators: ActuatorState
    wind: WindState
    air: aero.AirData  # air data of the current frame


def air_relative(p: X8Params, body: RigidBody, wind_ned) -> aero.AirData:
    t = ned_to_body(body.quaternion)
    return aero.air_data(t @ (body.velocity - wind_ned), atmosphere.density(-body.position[2]))


def derivatives_at(p: X8Params, body: RigidBody, actuators: ActuatorState, wind: WindState):
    """State derivatives (as a RigidBody of rates of change) and the air data at this state."""
    t = ned_to_body(body.quaternion)
    air = air_relative(p, body, wind.total_ned)
    force, moment = aero.forces_and_moments(p, air, body.rates - wind.turbulence_rates,
                                            actuators.surfaces, actuators.throttle)
    gravity = jnp.stack([jnp.zeros_like(p.gravity), jnp.zeros_like(p.gravity), p.gravity])
    acceleration = t.T @ force / p.mass + gravity
    rates_dot = rotational_acceleration(p.ixx, p.iyy, p.izz, p.j13, body.rates, moment)
    rates_of_change = RigidBody(position=body.velocity, velocity=acceleration,
                                quaternion=quaternion_rate(body.quaternion, body.rates),
                                rates=rates_dot)
    return rates_of_change, air


def initialize(p: X8Params, body: RigidBody, wind_config: WindConfig,
               turbulence=None) -> SimState:
    """The state at rest in its initial condition, derivatives computed (JSBSim's run_ic);
    the turbulence filters start at ``turbulence`` (6,), zero when None."""
    dtype = body.velocity.dtype
    actuators = init_actuators(dtype)
    wind = init_wind(wind_config, turbulence)
    d, air = derivatives_at(p, body, actuators, wind)
    derivatives = fill_histories(d.velocity, body.velocity, d.quaternion, d.rates)
    return SimState(body=body, derivatives=derivatives, actuators=actuators, wind=wind, air=air)


def initial_body(altitude, airspeed, dtype=jnp.float32) -> RigidBody:
    """Wings level, heading north, body velocity (airspeed, 0, 0), no rotation."""
    zero = jnp.zeros((), dtype)
    return RigidBody(position=jnp.stack([zero, zero, -jnp.asarray(altitude, dtype)]),
                     velocity=jnp.stack([jnp.asarray(airspeed, dtype), zero, zero]),
                     quaternion=quaternion_from_euler(zero, zero, zero),
                     rates=jnp.zeros((3,), dtype))


def step_wind(p: X8Params, state: SimState, config: WindConfig, body: RigidBody, normals,
              gust_index, profile: GustProfile, dt, switches: SimSwitches) -> WindState:
    """Winds of the new frame (``body``, after ``state``): gust clock, turbulence, total wind.

    ``gust_index`` is the gust (row of ``config.gust_ned``) that starts on this frame, or -1.
    """
    wind = state.wind
    t = ned_to_body(body.quaternion)
    running, frames, gust = wind.gust_running, wind.gust_frames, wind.gust_now_ned
    peak = wind.gust_peak_ned
    if switches.gusts:
        start = gust_index >= 0
        peak = jnp.where(start, config.gust_ned[jnp.maximum(gust_index, 0)], peak)
        running, frames, gust = step_gust(running, frames, start, peak, profile, dt)
    xi, turb_ned, turb_rates = wind.turbulence, jnp.zeros_like(gust), wind.turbulence_rates
    if switches.turbulence:
        airspeed = (state.air.airspeed if switches.turbulence_airspeed == "true" else
                    jnp.linalg.norm(t @ (body.velocity - config.steady_ned - gust)))
        xi = step_turbulence(wind.turbulence, normals, config, -body.position[2], airspeed,
                             p.span, dt)
        turb_ned, turb_rates = turbulence_to_frames(xi, config.turbulence_heading, t)
    return WindState(turbulence=xi, gust_running=running, gust_frames=frames, gust_peak_ned=peak,
                     total_ned=config.steady_ned + gust + turb_ned, gust_now_ned=gust,
                     turbulence_rates=turb_rates)


def step(p: X8Params, state: SimState, surface_commands, throttle_command, config: WindConfig,
         normals, gust_index, dt, switches: SimSwitches = SimSwitches(),
         profile: GustProfile = GustProfile()) -> SimState:
    """One frame. ``surface_commands`` (aileron, elevator) in [-1, 1]; ``throttle_command`` in
    [0, 1]; ``gust_index`` the gust that starts on this frame or -1 (see `wind.gust_trigger`)."""
    if switches.integrator == "jsbsim":
        body, history = propagate_jsbsim(state.body, state.derivatives, dt)
    else:
        body = propagate_rk4(
            state.body, lambda b: derivatives_at(p, b, state.actuators, state.wind)[0], dt)
        history = state.derivatives
    wind = step_wind(p, state, config, body, normals, gust_index, profile, dt, switches)
    actuators = step_actuators(p, state.actuators, surface_commands, throttle_command, dt)
    d, air = derivatives_at(p, body, actuators, wind)
    derivatives = history.replace(acceleration=d.velocity, quaternion_dot=d.quaternion,
                                  rates_dot=d.rates)
    return SimState(body=body, derivatives=derivatives, actuators=actuators, wind=wind, air=air)


def attitude(state: SimState) -> jnp.ndarray:
    """(phi, theta, psi) [rad]."""
    return euler_from_dcm(ned_to_body(state.body.quaternion))
