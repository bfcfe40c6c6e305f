"""Flight-control chain: Tustin second-order surface filters, rate limit, clip, throttle lag.

The discretisation is JSBSim's ``<filter type="SECOND_ORDER_FILTER">`` and ``LAG_FILTER``
(bilinear rule, no prewarping), with coefficients derived from wn, zeta and dt. The rate limit
acts after the filter and keeps its state before the clip, as a JSBSim ``<actuator>`` placed
after the filter does.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from x8jax.sim.params import X8Params


@struct.dataclass
class ActuatorState:
    """Filter memories per surface channel (aileron, elevator) and the throttle lag."""

    surface_inputs: jnp.ndarray  # (2, 2): inputs u_{k-1}, u_{k-2} per channel [rad]
    surface_filter: jnp.ndarray  # (2, 2): filter outputs y_{k-1}, y_{k-2} per channel [rad]
    surface_limited: jnp.ndarray  # (2,): rate-limited output before the clip [rad]
    surfaces: jnp.ndarray  # (2,): surface positions after the clip [rad]
    throttle_input: jnp.ndarray  # previous throttle command
    throttle: jnp.ndarray  # filtered throttle position


def init_actuators(dtype=jnp.float32) -> ActuatorState:
    z2 = jnp.zeros((2,), dtype)
    return ActuatorState(surface_inputs=jnp.zeros((2, 2), dtype),
                         surface_filter=jnp.zeros((2, 2), dtype), surface_limited=z2,
                         surfaces=z2, throttle_input=jnp.zeros((), dtype),
                         throttle=jnp.zeros((), dtype))


def second_order_coefficients(wn, zeta, dt):
    """Tustin coefficients (ca, cb, cc, cd, ce) of H(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    c1, c2, c3, c4, c5, c6 = 0.0, 0.0, wn**2, 1.0, 2.0 * zeta * wn, wn**2
    den = 4.0 * c4 + 2.0 * c5 * dt + c6 * dt**2
    ca = (4.0 * c1 + 2.0 * c2 * dt + c3 * dt**2) / den
    cb = (2.0 * c3 * dt**2 - 8.0 * c1) / den
    cc = (4.0 * c1 - 2.0 * c2 * dt + c3 * dt**2) / den
    cd = (2.0 * c6 * dt**2 - 8.0 * c4) / den
    ce = (4.0 * c4 - 2.0 * c5 * dt + c6 * dt**2) / den
    return ca, cb, cc, cd, ce


def lag_coefficients(bandwidth, dt):
    """Tustin coefficients (ca, cb) of the first-order lag a / (s + a)."""
    ca = dt * bandwidth / (2.0 + dt * bandwidth)
    cb = (2.0 - dt * bandwidth) / (2.0 + dt * bandwidth)
    return ca, cb


def step_actuators(p: X8Params, state: ActuatorState, surface_commands: jnp.ndarray,
                   throttle_command: jnp.ndarray, dt) -> ActuatorState:
    """One frame of the chain. ``surface_commands`` are (aileron, elevator) in [-1, 1]."""
    u = surface_commands * p.surface_gain
    ca, cb, cc, cd, ce = second_order_coefficients(p.surface_wn, p.surface_zeta, dt)
    u1, u2 = state.surface_inputs[0], state.surface_inputs[1]
    y1, y2 = state.surface_filter[0], state.surface_filter[1]
    y = ca * u + cb * u1 + cc * u2 - cd * y1 - ce * y2
    max_change = p.surface_rate_limit * dt
    limited = state.surface_limited + jnp.clip(y - state.surface_limited, -max_change, max_change)
    limited = jnp.where(jnp.isfinite(max_change), limited, y)  # exact pass-through when unlimited
    surfaces = jnp.clip(limited, -p.surface_limit, p.surface_limit)

    ta, tb = lag_coefficients(p.throttle_bandwidth, dt)
    throttle = ta * (throttle_command + state.throttle_input) + tb * state.throttle
    return ActuatorState(surface_inputs=jnp.stack([u, u1]), surface_filter=jnp.stack([y, y1]),
                         surface_limited=limited, surfaces=surfaces,
                         throttle_input=jnp.asarray(throttle_command, throttle.dtype),
                         throttle=throttle)
