"""Airframe randomisation (beyond the paper, ours): a perturbed `X8Params` per episode.

The paper's environment could randomise the airframe (its ``rand_fdm`` option) but the study
did not use it, and we do not have its ranges: every range here is ours. An episode's airframe
is ``perturb(x8, factors)`` with one factor per entry of `RANGES`,
``factor_i = 1 + scale * RANGES_i * u_i``, ``u_i ~ U(-1, 1)``: a relative uncertainty of about
10 % on what is weighed or measured on the ground (mass, inertia, static thrust) and 20 % on
what comes from aerodynamic identification (drag and the moment derivatives), except lift: 10 %,
the best identified of the coefficients.

Choices:

* Inertia: ``j13`` scales with ``sqrt(f_ixx * f_izz)``, i.e. J' = D J D with
  D = diag(sqrt(f_ixx), sqrt(f_iyy), sqrt(f_izz)). This congruence keeps J positive definite
  for any positive factors (det scales by f_ixx f_iyy f_izz) and keeps the product of inertia's
  ratio j13 / sqrt(ixx izz). A fixed j13 would not: the nominal ixx izz - j13^2 is 0.21 kg^2 m^4
  (ixx izz = 1.08), and ixx, izz both 10 % low leave 0.004 (15 % low: indefinite). The
  nominal J (principal moments 0.10, 0.17, 2.01 kg m^2) already breaks the rigid-body triangle
  inequality, so only definiteness is kept, not physical realisability.
* Lift and drag: the tables' value rows scale (``cl_table``, ``cd_table``; the alpha row stays),
  post-stall values included. Their factors also scale the closed-form (``gryte``) fields in
  `CLOSED_FORM`, so one factor vector perturbs either aero model: the attached-flow lift line
  (``cl_0`` and ``cl_alpha``, as the table's values scale at every alpha) and the parasitic
  drag ``cd_p`` (induced drag follows the lift; the stall blend's flat plate terms do not
  scale).
* Moments: pitch stiffness and damping (``cm_alpha``, ``cm_q``), elevator power ``cm_de``, roll
  damping ``croll_p``, roll due to yaw rate ``croll_r``, aileron power ``croll_da``, weathercock
  stability ``cn_beta`` and yaw damping ``cn_r``. ``cm_0`` is not scaled: trim moves through
  ``cm_alpha`` and ``cm_de`` already.
* Not randomised: geometry (span, chord, area: measured; ``span`` also scales the turbulence),
  gravity, the actuators and the remaining derivatives (side force, the lift and drag
  increments, ``croll_beta``, ``cn_p``, ``cn_da``).

Factors stay positive (no sign flip) for ``scale < MAX_SCALE``. `LEVEL_SCALE` gives the
evaluation levels as multiples of the ranges; ``severe`` (1.5) goes beyond the training ranges
(``airframe_mix`` trains at 1.0) on purpose, to test generalisation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from x8jax.sim.params import X8Params

# X8Params field -> relative half-width of its factor; the order is the factor vector's.
RANGES = {
    "mass": 0.10,
    "ixx": 0.10,
    "iyy": 0.10,
    "izz": 0.10,
    "cd_table": 0.20,  # C_D(alpha) values, and cd_p
    "cl_table": 0.10,  # C_L(alpha) values, and cl_0, cl_alpha
    "cm_alpha": 0.20,
    "cm_q": 0.20,
    "croll_r": 0.20,
    "croll_p": 0.20,
    "croll_da": 0.20,
    "cm_de": 0.20,
    "cn_beta": 0.20,
    "cn_r": 0.20,
    "thrust_per_throttle": 0.10,
}
SIZE = len(RANGES)
TABLES = ("cl_table", "cd_table")
CLOSED_FORM = {"cd_table": ("cd_p",), "cl_table": ("cl_0", "cl_alpha")}
MAX_SCALE = 1.0 / max(RANGES.values())  # the scale beyond which a factor can reach zero
LEVEL_SCALE = {"off": 0.0, "light": 0.5, "moderate": 1.0, "severe": 1.5}


def draw_factors(key, scale, dtype=jnp.float32) -> jnp.ndarray:
    """(SIZE,) factors 1 + scale * RANGES * U(-1, 1); ``scale`` may be traced."""
    u = jax.random.uniform(key, (SIZE,), dtype, -1.0, 1.0)
    return 1.0 + jnp.asarray(scale, dtype) * jnp.asarray(tuple(RANGES.values()), dtype) * u


def factor_bounds(scale) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the factors at ``scale``, float64."""
    width = float(scale) * np.asarray(tuple(RANGES.values()), np.float64)
    return 1.0 - width, 1.0 + width


def perturb(x8: X8Params, factors) -> X8Params:
    """``x8`` with the `RANGES` fields (and their `CLOSED_FORM` fields) times their factors and
    j13 times sqrt(f_ixx f_izz); tables scale their value row. Pure: jit and vmap it."""
    factors = jnp.asarray(factors)
    f = {name: factors[i] for i, name in enumerate(RANGES)}
    changes = {"j13": x8.j13 * jnp.sqrt(f["ixx"] * f["izz"])}
    for name, factor in f.items():
        value = getattr(x8, name)
        changes[name] = (jnp.asarray(value).at[1].multiply(factor) if name in TABLES
                         else value * factor)
        for other in CLOSED_FORM.get(name, ()):
            changes[other] = getattr(x8, other) * factor
    return x8.replace(**changes)
