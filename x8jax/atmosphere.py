"""ISA 1976 standard atmosphere (troposphere), as JSBSim's FGStandardAtmosphere computes it.

JSBSim evaluates the standard atmosphere at the geopotential altitude; so do we. Only the
troposphere (below 11 km) is modelled: the task flies at 600 m.
"""

import jax.numpy as jnp

SEA_LEVEL_TEMPERATURE = 288.15  # K
SEA_LEVEL_PRESSURE = 101325.0  # Pa
LAPSE_RATE = -0.0065  # K/m
GAS_CONSTANT_AIR = 287.05287  # J/(kg K)
STANDARD_GRAVITY = 9.80665  # m/s^2, defines geopotential altitude
EARTH_RADIUS_GEOPOTENTIAL = 6356766.0  # m, radius used by the ISA for geopotential altitude


def geopotential_altitude(h: jnp.ndarray) -> jnp.ndarray:
    return h * EARTH_RADIUS_GEOPOTENTIAL / (EARTH_RADIUS_GEOPOTENTIAL + h)


def temperature(h: jnp.ndarray) -> jnp.ndarray:
    """Static temperature [K] at geometric altitude h [m]."""
    return SEA_LEVEL_TEMPERATURE + LAPSE_RATE * geopotential_altitude(h)


def pressure(h: jnp.ndarray) -> jnp.ndarray:
    """Static pressure [Pa] at geometric altitude h [m]."""
    exponent = -STANDARD_GRAVITY / (GAS_CONSTANT_AIR * LAPSE_RATE)
    return SEA_LEVEL_PRESSURE * (temperature(h) / SEA_LEVEL_TEMPERATURE) ** exponent


def density(h: jnp.ndarray) -> jnp.ndarray:
    """Air density [kg/m^3] at geometric altitude h [m]."""
    return pressure(h) / (GAS_CONSTANT_AIR * temperature(h))
