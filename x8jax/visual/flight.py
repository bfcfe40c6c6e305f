"""What a replay of a flight needs beyond the protocol's `Trajectory`: the full attitude, the
position, the air data and the wind, recorded step by step.

The recording is a ``record`` hook of `x8jax.task.evaluate.rollout_episode` (or one call per step in
the Gymnasium environment when it renders), so the evaluation's own programs, which record a
`Trajectory` only, stay as they are. The renderer (`x8jax.visual.render`) and the FlightGear stream
(`x8jax.visual.flightgear`) read a `FlightRecord` of numpy arrays on the host.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from x8jax.sim import simulator
from x8jax.task.evaluate import Trajectory, make_first_seed_rollout, trajectory_record


@struct.dataclass
class FlightRecord:
    """Per-step records, shapes (..., steps, ...) as `Trajectory`'s."""

    trajectory: Trajectory
    euler: jnp.ndarray  # (.., 3) phi, theta, psi [rad]
    position_ned: jnp.ndarray  # (.., 3) north, east, down from the start [m]
    velocity_ned: jnp.ndarray  # (.., 3) [m/s]
    airspeed: jnp.ndarray  # (..,) true airspeed [m/s]
    alpha_beta: jnp.ndarray  # (.., 2) angle of attack, sideslip [rad]
    rates: jnp.ndarray  # (.., 3) body rates p, q, r [rad/s]
    wind_ned: jnp.ndarray  # (.., 3) this frame's wind, steady + gust + turbulence [m/s]


def flight_record(obs, state, action, info, alive) -> FlightRecord:
    """A step's `FlightRecord` entry (the ``record`` hook of `x8jax.task.evaluate.rollout_episode`)."""
    sim = state.sim
    return FlightRecord(trajectory=trajectory_record(obs, state, action, info, alive),
                        euler=simulator.attitude(sim), position_ned=sim.body.position,
                        velocity_ned=sim.body.velocity,
                        airspeed=sim.air.airspeed, alpha_beta=jnp.stack([sim.air.alpha,
                                                                         sim.air.beta]),
                        rates=sim.body.rates, wind_ned=sim.wind.total_ned)


def record_flight(policy, policy_params_batch, env_params, target, key,
                  num_steps: int = 2000) -> FlightRecord:
    """The first seed of ``policy_params_batch`` flying one ``target`` (2,) [rad]: a
    `FlightRecord` of numpy arrays, shapes (steps, ...)."""
    fly = make_first_seed_rollout(policy, num_steps, flight_record)
    targets = jnp.asarray(target, env_params.target_low.dtype).reshape(1, 2)
    flown = jax.device_get(fly(policy_params_batch, env_params, targets, key))
    return jax.tree.map(lambda x: np.asarray(x[0]), flown)


def stack_records(records: list) -> FlightRecord:
    """One `FlightRecord` (steps, ...) from a list of single-step entries (host arrays)."""
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *records)
