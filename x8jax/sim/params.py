"""The Skywalker X8 parameter set: one pytree, one place.

Every number that describes the airframe lives here. The JAX simulator reads these values and
the JSBSim aircraft used by `validation/` is generated from them, so the two can never drift
apart. Variants are values of this pytree, not forks of the code:

* ``icinco`` (default): the simulator behind Olivares et al. 2024 -- JSBSim's X8 as of June 2024,
  with J13 = +0.9343, tabulated CL/CD in alpha and a linear Cm.
* ``gryte``: Gryte et al. 2018's parameter set -- J13 = -0.9343 and the closed-form, stall-blended
  CL, CD and Cm.

The surface rate limit is an option on either (``surface_rate_limit``, rad/s; ``inf`` = none,
which is what the paper's simulator effectively had).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from flax import struct

DEG = math.pi / 180.0
FT = 0.3048  # metres per foot
LBF = 4.4482216152605  # newtons per pound-force

VARIANTS = ("icinco", "gryte")
AERO_MODELS = ("table", "gryte")

# (alpha [rad], C_L) of the paper-era JSBSim model.
CL_TABLE = np.array([
    (-1.5714, -0.0028), (-1.4614, -0.2135), (-1.3252, -0.4569), (-1.0581, -0.7448),
    (-0.9691, -0.7705), (-0.7491, -0.6746), (-0.4925, -0.3937), (-0.3406, -0.2369),
    (-0.2987, -0.3492), (-0.2725, -0.5412), (-0.2254, -0.7308), (-0.1573, -0.5412),
    (-0.0682, -0.1596), (-0.0001, 0.1119), (0.1308, 0.6222), (0.2146, 0.8960),
    (0.2722, 0.5800), (0.3403, 0.2453), (0.5288, 0.4466), (0.6441, 0.5777),
    (0.7802, 0.7041), (0.9583, 0.7696), (1.1940, 0.6362), (1.3511, 0.4092),
    (1.4821, 0.1751), (1.5711, 0.0042),
]).T

# (alpha [rad], C_D) of the paper-era JSBSim model.
CD_TABLE = np.array([
    (-1.5702, 2.1255), (-1.4497, 1.8147), (-1.2088, 1.2558), (-0.9941, 0.8538),
    (-0.6641, 0.3734), (-0.2294, 0.0500), (0.0011, 0.0155), (0.2839, 0.0971),
    (0.5039, 0.2541), (0.7553, 0.5524), (0.9910, 0.9104), (1.1952, 1.3060),
    (1.3681, 1.7173), (1.5723, 2.2448),
]).T


@struct.dataclass
class X8Params:
    """Airframe, aerodynamics, propulsion and actuators of the X8 (SI units, radians)."""

    # Mass and geometry. Aero reference point, CG and thrust point coincide.
    mass: float = 3.364
    ixx: float = 1.2290
    iyy: float = 0.1702
    izz: float = 0.8808
    j13: float = 0.9343  # J = [[ixx, 0, j13], [0, iyy, 0], [j13, 0, izz]]
    wing_area: float = 0.75
    span: float = 2.10
    chord: float = 0.3571
    gravity: float = 9.80665

    # Propulsion: thrust along body x, proportional to the filtered throttle.
    thrust_per_throttle: float = 26.247

    # Lift and drag in alpha: tables (icinco) or Gryte's closed forms.
    aero_model: str = struct.field(pytree_node=False, default="table")
    cl_table: jnp.ndarray = struct.field(default_factory=lambda: jnp.asarray(CL_TABLE))
    cd_table: jnp.ndarray = struct.field(default_factory=lambda: jnp.asarray(CD_TABLE))
    cl_0: float = 0.08674  # Gryte closed forms only
    cl_alpha: float = 4.0203
    stall_m: float = 50.0
    stall_alpha0: float = 0.267
    cd_p: float = 0.0102
    oswald: float = 0.9935
    cm_flat_plate: float = -0.2168

    # Remaining stability and control derivatives.
    cl_q: float = 3.87
    cl_de: float = 0.2781
    cd_beta: float = -0.0058
    cd_beta2: float = 0.1478
    cd_de: float = 0.0633
    cy_beta: float = -0.2239
    cy_p: float = -0.1374
    cy_r: float = 0.0839
    cy_da: float = 0.0433
    croll_beta: float = -0.0849
    croll_p: float = -0.4042
    croll_r: float = 0.0555
    croll_da: float = 0.1202
    cm_0: float = 0.0227
    cm_alpha: float = -0.4629
    cm_q: float = -1.3012
    cm_de: float = -0.2292
    cn_beta: float = 0.0283
    cn_p: float = 0.0044
    cn_r: float = -0.072
    cn_da: float = -0.00339

    # Actuators: command in [-1, 1] x surface_gain -> Tustin 2nd-order filter -> rate limit -> clip.
    surface_gain: float = 0.5235  # rad per unit command (30 deg as the paper's model writes it)
    surface_limit: float = 0.5235  # output clip, rad
    surface_wn: float = 100.0  # rad/s
    surface_zeta: float = 1.0 / math.sqrt(2.0)
    surface_rate_limit: float = math.inf  # rad/s; 200 deg/s = 3.4907 when enabled
    throttle_bandwidth: float = 5.0  # 1/tau of the first-order throttle lag, 1/s

    @property
    def inertia(self) -> jnp.ndarray:
        z = jnp.zeros_like(jnp.asarray(self.ixx))
        return jnp.array([[self.ixx, z, self.j13], [z, self.iyy, z], [self.j13, z, self.izz]])


SURFACE_RATE_LIMIT_200 = 200.0 * DEG


def x8_params(variant: str = "icinco", rate_limit: bool = False, **overrides) -> X8Params:
    """The X8 of a named variant; ``rate_limit`` enables the 200 deg/s surface rate limit."""
    if variant == "icinco":
        p = X8Params()
    elif variant == "gryte":
        p = X8Params(j13=-0.9343, aero_model="gryte", cm_0=0.018, cm_alpha=-0.2524,
                     chord=0.35714286)
    else:
        raise ValueError(f"unknown X8 variant {variant!r}; choose one of {VARIANTS}")
    if rate_limit:
        p = p.replace(surface_rate_limit=SURFACE_RATE_LIMIT_200)
    if overrides:
        unknown = set(overrides) - set(X8Params.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown X8Params fields {sorted(unknown)}")
        p = p.replace(**overrides)
    if p.aero_model not in AERO_MODELS:
        raise ValueError(f"unknown aero_model {p.aero_model!r}; choose one of {AERO_MODELS}")
    return p
