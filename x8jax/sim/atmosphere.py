"""ISA 1976 standard atmosphere (troposphere), as JSBSim's FGStandardAtmosphere computes it.

JSBSim evaluates the standard atmosphere at the geopotential altitude; so do we. Only the
troposphere (below 11 km) is modelled: the task flies at 600 m. The constants are JSBSim's own:
a sea-level pressure of 2116.228 lbf/ft^2 (101325.54 Pa, not 101325) and the gas constant of dry
air from R* = 8.31432 J/(mol K) and M = 28.9645 g/mol; with them the density at 600 m agrees with
JSBSim's ``atmosphere/rho-slugs_ft3`` to about 1e-11 (the textbook values differ by 8e-6).
"""

import jax.numpy as jnp

from x8jax.sim.params import FT, LBF

SEA_LEVEL_TEMPERATURE = 288.15  # K
SEA_LEVEL_PRESSURE = 2116.228 * LBF / FT**2  # Pa (JSBSim's 2116.228 psf)
LAPSE_RATE = -0.0065  # K/m
GAS_CONSTANT_AIR = 8314.32 / 28.9645  # J/(kg K), R* / M_air as JSBSim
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
