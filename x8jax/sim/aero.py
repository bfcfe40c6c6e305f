"""Air data and the X8's aerodynamic and propulsive forces and moments.

Forces are built in wind axes ([-D, Y, -L]) and rotated to body axes with the full
wind-to-body matrix; moments are body axes. Non-dimensional rates use the aerodynamic rates
(body rates minus turbulence rates). All about the CG: no moment arms.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from x8jax.sim.params import X8Params


@struct.dataclass
class AirData:
    """What the airframe sees of the air: airspeed [m/s], alpha, beta [rad], density [kg/m^3]."""

    airspeed: jnp.ndarray
    alpha: jnp.ndarray
    beta: jnp.ndarray
    density: jnp.ndarray


def air_data(v_air_body: jnp.ndarray, rho: jnp.ndarray) -> AirData:
    """Airspeed, angle of attack and sideslip from the air-relative body velocity (u, v, w)."""
    u, v, w = v_air_body[0], v_air_body[1], v_air_body[2]
    airspeed = jnp.sqrt(u * u + v * v + w * w)
    alpha = jnp.arctan2(w, u)
    beta = jnp.arctan2(v, jnp.sqrt(u * u + w * w))
    return AirData(airspeed=airspeed, alpha=alpha, beta=beta, density=rho)


def interp_clamped(x: jnp.ndarray, xs: jnp.ndarray, ys: jnp.ndarray) -> jnp.ndarray:
    """Linear interpolation of ``ys`` over increasing break points ``xs``, clamped at the end
    points (JSBSim's tables); `jnp.interp`'s arithmetic, bit for bit.

    The segment is found by comparing ``x`` with every break point (``compare_all``): for
    tables this short that is one fused pass, where `jnp.interp`'s binary search is a while
    loop, and each loop split the compiled step and cost a batch-1024 step about 10 %.
    """
    last = xs.shape[-1] - 1
    i = jnp.clip(jnp.searchsorted(xs, x, side="right", method="compare_all"), 1, last)
    x0, y0 = xs[i - 1], ys[i - 1]
    inside = y0 + (x - x0) / (xs[i] - x0) * (ys[i] - y0)
    return jnp.where(x < xs[0], ys[0], jnp.where(x > xs[last], ys[last], inside))


def stall_blend(alpha: jnp.ndarray, p: X8Params) -> jnp.ndarray:
    """Gryte 2018's sigmoid sigma(alpha): 0 in attached flow, 1 past the stall."""
    m, a0 = p.stall_m, p.stall_alpha0
    e_minus = jnp.exp(jnp.clip(-m * (alpha - a0), -60.0, 60.0))
    e_plus = jnp.exp(jnp.clip(m * (alpha + a0), -60.0, 60.0))
    return (1.0 + e_minus + e_plus) / ((1.0 + e_minus) * (1.0 + e_plus))


def lift_drag_pitch_static(alpha: jnp.ndarray, p: X8Params):
    """The alpha-only parts of C_L, C_D and C_m for the chosen aero model."""
    if p.aero_model == "table":
        cl = interp_clamped(alpha, p.cl_table[0], p.cl_table[1])
        cd = interp_clamped(alpha, p.cd_table[0], p.cd_table[1])
        cm = p.cm_0 + p.cm_alpha * alpha
        return cl, cd, cm
    sigma = stall_blend(alpha, p)
    sign = jnp.sign(alpha)
    sin_a, cos_a = jnp.sin(alpha), jnp.cos(alpha)
    attached_cl = p.cl_0 + p.cl_alpha * alpha
    aspect_ratio = p.span**2 / p.wing_area
    cl = (1.0 - sigma) * attached_cl + sigma * 2.0 * sign * sin_a**2 * cos_a
    cd = (p.cd_p + (1.0 - sigma) * attached_cl**2 / (jnp.pi * p.oswald * aspect_ratio)
          + sigma * 2.0 * sign * sin_a**3)
    cm = (1.0 - sigma) * (p.cm_0 + p.cm_alpha * alpha) + sigma * p.cm_flat_plate * sign * sin_a**2
    return cl, cd, cm


def wind_to_body(alpha: jnp.ndarray, beta: jnp.ndarray) -> jnp.ndarray:
    ca, sa, cb, sb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta), jnp.sin(beta)
    z = jnp.zeros_like(alpha)
    return jnp.array([[ca * cb, -ca * sb, -sa], [sb, cb, z], [sa * cb, -sa * sb, ca]])


def forces_and_moments(p: X8Params, air: AirData, aero_rates: jnp.ndarray,
                       surfaces: jnp.ndarray, throttle: jnp.ndarray):
    """Body-axis force [N] and moment [N m] from aerodynamics and thrust.

    ``surfaces`` = (aileron, elevator) positions in rad, ``throttle`` the filtered throttle.
    """
    da, de = surfaces[0], surfaces[1]
    alpha, beta, va = air.alpha, air.beta, air.airspeed
    safe_va = jnp.where(va > 1e-3, va, 1.0)
    half_b_over_v = jnp.where(va > 1e-3, p.span / (2.0 * safe_va), 0.0)
    half_c_over_v = jnp.where(va > 1e-3, p.chord / (2.0 * safe_va), 0.0)
    p_hat = aero_rates[0] * half_b_over_v
    q_hat = aero_rates[1] * half_c_over_v
    r_hat = aero_rates[2] * half_b_over_v

    cl_static, cd_static, cm_static = lift_drag_pitch_static(alpha, p)
    c_lift = cl_static + p.cl_q * q_hat + p.cl_de * de
    c_drag = cd_static + p.cd_beta * jnp.abs(beta) + p.cd_beta2 * beta**2 + p.cd_de * jnp.abs(de)
    c_side = p.cy_beta * beta + p.cy_p * p_hat + p.cy_r * r_hat + p.cy_da * da
    c_roll = p.croll_beta * beta + p.croll_p * p_hat + p.croll_r * r_hat + p.croll_da * da
    c_pitch = cm_static + p.cm_q * q_hat + p.cm_de * de
    c_yaw = p.cn_beta * beta + p.cn_p * p_hat + p.cn_r * r_hat + p.cn_da * da

    qbar_s = 0.5 * air.density * va**2 * p.wing_area
    force_wind = qbar_s * jnp.stack([-c_drag, c_side, -c_lift])
    force = wind_to_body(alpha, beta) @ force_wind
    force = force.at[0].add(p.thrust_per_throttle * throttle)
    moment = qbar_s * jnp.stack([p.span * c_roll, p.chord * c_pitch, p.span * c_yaw])
    return force, moment
