"""Wind: constant wind, MIL-F-8785C Dryden turbulence (JSBSim's "Milspec") and 1-cos gusts.

All winds are NED velocities *toward which* the air moves. Turbulence follows JSBSim's discrete
Milspec model channel for channel (u, v, w, p, q, r), with the altitude-dependent scales in feet
as the standard writes them, and takes its four unit normals per frame as an input, so either
``jax.random`` or a port of JSBSim's own generator can drive it.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from x8jax.sim.aero import interp_clamped
from x8jax.sim.params import FT

LEVELS = ("off", "light", "moderate", "severe")
LEVEL_WIND_SPEED = np.array([0.0, 7.0, 15.0, 23.0])  # constant wind and gust peak, m/s
LEVEL_TURBULENCE_W20 = np.array([0.0, 25.0, 50.0, 75.0]) * FT  # wind at 20 ft, m/s
LEVEL_EXCEEDANCE_ROW = np.array([0, 3, 4, 6])  # probability-of-exceedance row per level

# Milspec probability-of-exceedance table: sigma [ft/s] against altitude [ft]; row 0 = none.
EXCEEDANCE_ALTITUDES_FT = np.array(
    [500, 1750, 3750, 7500, 15000, 25000, 35000, 45000, 55000, 65000, 75000, 80000], float)
EXCEEDANCE_SIGMA_FT = np.array([
    [0.0] * 12,
    [3.2, 2.2, 1.5, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [4.2, 3.6, 3.3, 1.6, 0, 0, 0, 0, 0, 0, 0, 0],
    [6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0, 0, 0, 0, 0],
    [8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0, 0, 0],
    [11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1],
    [15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1],
    [18.7, 21.5, 28.4, 30.2, 30.7, 31.0, 25.2, 23.1, 17.5, 10.7, 8.4, 7.2],
])


def level_index(level: str) -> int:
    if level not in LEVELS:
        raise ValueError(f"unknown wind level {level!r}; choose one of {LEVELS}")
    return LEVELS.index(level)


@struct.dataclass
class WindConfig:
    """One episode's wind, drawn at reset."""

    steady_ned: jnp.ndarray  # (3,) constant wind, m/s
    gust_ned: jnp.ndarray  # (gusts, 3) each gust's peak velocity (magnitude x direction), m/s
    turbulence_w20: jnp.ndarray  # wind speed at 20 ft, m/s (sets sigma at low altitude)
    turbulence_row: jnp.ndarray  # int, probability-of-exceedance row (0 = no turbulence)
    turbulence_heading: jnp.ndarray  # psi_w [rad]: rotates the linear turbulence into NED


def steady_wind_heading(steady_ned: jnp.ndarray) -> jnp.ndarray:
    """JSBSim's psi_w: atan2(east, north), left at 0 while the north component is zero."""
    return jnp.where(steady_ned[0] != 0.0, jnp.arctan2(steady_ned[1], steady_ned[0]), 0.0)


@struct.dataclass
class GustProfile:
    """1-cos gust timing (JSBSim's cosine gust), durations in s."""

    startup: float = 0.25
    steady: float = 0.5
    end: float = 0.25


@struct.dataclass
class WindState:
    """What changes each frame: turbulence filters, the gust clock, and this frame's wind."""

    turbulence: jnp.ndarray  # (6,) linear [m/s] and angular [rad/s] channels u v w p q r
    gust_running: jnp.ndarray  # bool
    gust_frames: jnp.ndarray  # int, frames since the gust started
    gust_peak_ned: jnp.ndarray  # (3,) peak velocity of the gust started last, m/s
    total_ned: jnp.ndarray  # (3,) steady + gust + turbulence, m/s
    gust_now_ned: jnp.ndarray  # (3,) this frame's gust, m/s
    turbulence_rates: jnp.ndarray  # (3,) body-axis turbulence rates, rad/s


def init_wind(config: WindConfig, turbulence=None) -> WindState:
    """The wind of the initial frame: still air, with the turbulence filters at ``turbulence``
    (6,) (zero when None).

    The paper's environment writes the episode's wind after JSBSim's ``run_ic`` (the IC wind is
    unusable), so the initial frame -- its air data and the derivatives of the first integration
    step -- sees no wind; the wind acts from the first step on. The filter state is what the
    first step's turbulence continues from.
    """
    dtype = config.steady_ned.dtype
    zero3 = jnp.zeros((3,), dtype)
    turbulence = jnp.zeros((6,), dtype) if turbulence is None else jnp.asarray(turbulence, dtype)
    return WindState(turbulence=turbulence, gust_running=jnp.asarray(False),
                     gust_frames=jnp.asarray(0, jnp.int32), gust_peak_ned=zero3,
                     total_ned=zero3, gust_now_ned=zero3, turbulence_rates=zero3)


def gust_trigger(time_step, gust_steps):
    """Index of the gust that starts on step ``time_step`` (into ``gust_steps``), or -1."""
    hits = time_step == gust_steps
    return jnp.where(jnp.any(hits), jnp.argmax(hits), -1)


def gust_factor(elapsed, profile: GustProfile):
    """The 1-cos profile in [0, 1] at ``elapsed`` seconds after the start."""
    t0, t1, t2 = profile.startup, profile.steady, profile.end
    rise = 0.5 * (1.0 - jnp.cos(jnp.pi * elapsed / t0))
    fall = 0.5 * (1.0 - jnp.cos(jnp.pi * (1.0 - (elapsed - t0 - t1) / t2)))
    return jnp.where(elapsed <= t0, rise,
                     jnp.where(elapsed <= t0 + t1, 1.0,
                               jnp.where(elapsed <= t0 + t1 + t2, fall, 0.0)))


def step_gust(running, frames, start, gust_ned, profile: GustProfile, dt):
    """One frame of the gust clock. Returns (running, frames, gust wind NED this frame).

    As in JSBSim: the frame on which ``start`` is seen uses elapsed time 0; the clock advances
    after the profile is evaluated, and the frame on which it passes the total is already zero.
    """
    running = running | start
    frames = jnp.where(start, 0, frames)
    factor = gust_factor(frames * dt, profile)
    frames = frames + running.astype(frames.dtype)
    total = profile.startup + profile.steady + profile.end
    # JSBSim accumulates elapsed time in double; its clock reaches the total after
    # total/dt frames (one rounding error above it). Half a frame of slack keeps float32 exact.
    finished = running & (frames * dt > total - 0.5 * dt)
    gust = jnp.where(running & ~finished, factor, 0.0) * gust_ned
    running = running & ~finished
    frames = jnp.where(finished, 0, frames)
    return running, frames, gust


def turbulence_scales(altitude, config: WindConfig):
    """Milspec scale lengths [m] and intensities [m/s]: (L_u, L_w, sigma_u, sigma_w)."""
    h = jnp.maximum(altitude / FT, 10.0)
    w20 = config.turbulence_w20 / FT
    poe = interp_clamped(h, jnp.asarray(EXCEEDANCE_ALTITUDES_FT, h.dtype),
                         jnp.asarray(EXCEEDANCE_SIGMA_FT, h.dtype)[config.turbulence_row])
    low_factor = 0.177 + 0.000823 * h
    low = (h / low_factor**1.2, h, 0.1 * w20 / low_factor**0.4, 0.1 * w20)
    blend = (h - 1000.0) / 1000.0
    mid_length = 1000.0 + blend * 750.0
    mid_sigma = 0.1 * w20 + blend * (poe - 0.1 * w20)
    mid = (mid_length, mid_length, mid_sigma, mid_sigma)
    high = (jnp.full_like(h, 1750.0), jnp.full_like(h, 1750.0), poe, poe)
    pick = lambda a, b, c: jnp.where(h <= 1000.0, a, jnp.where(h <= 2000.0, b, c))
    l_u, l_w, s_u, s_w = (pick(a, b, c) * FT for a, b, c in zip(low, mid, high))
    return l_u, l_w, s_u, s_w


@struct.dataclass
class DrydenFilters:
    """Coefficients of the six discrete Dryden filters at one altitude and airspeed.

    ``a_*`` are T / tau per channel, ``sigma_*`` the intensities [m/s, rad/s], ``gain_q`` and
    ``gain_r`` the factors of the w and v increments that drive q and r.
    """

    a_u: jnp.ndarray
    a_w: jnp.ndarray
    a_p: jnp.ndarray
    a_q: jnp.ndarray
    a_r: jnp.ndarray
    sigma_u: jnp.ndarray
    sigma_w: jnp.ndarray
    sigma_p: jnp.ndarray
    gain_q: jnp.ndarray
    gain_r: jnp.ndarray


def dryden_filters(config: WindConfig, altitude, airspeed, span, dt) -> DrydenFilters:
    """The filters of `step_turbulence` (T / tau written without dividing by the airspeed)."""
    l_u, l_w, s_u, s_w = turbulence_scales(altitude, config)
    l_p = jnp.sqrt(l_w * span) / 2.6
    return DrydenFilters(
        a_u=dt * airspeed / l_u, a_w=dt * airspeed / l_w, a_p=dt * airspeed / l_p,
        a_q=dt * jnp.pi * airspeed / (4.0 * span), a_r=dt * jnp.pi * airspeed / (3.0 * span),
        sigma_u=s_u, sigma_w=s_w, sigma_p=1.9 * s_w / jnp.sqrt(l_w * span),
        gain_q=jnp.pi / (4.0 * span), gain_r=jnp.pi / (3.0 * span))


def step_turbulence(xi, normals, config: WindConfig, altitude, airspeed, span, dt):
    """One frame of the discrete Dryden filters (MIL-HDBK-1797 Euler form, as JSBSim).

    ``normals`` are the frame's four unit normals in the order n_u, n_v, n_w, n_p. ``airspeed``
    is the speed relative to the steady wind and gust (turbulence excluded).
    Returns the new channels (u, v, w, p, q, r).
    """
    f = dryden_filters(config, altitude, airspeed, span, dt)
    xu, xv, xw, xp, xq, xr = (xi[i] for i in range(6))
    nu, nv, nw, np_ = normals[0], normals[1], normals[2], normals[3]
    xu_new = (1.0 - f.a_u) * xu + f.sigma_u * jnp.sqrt(2.0 * f.a_u) * nu
    xv_new = (1.0 - 2.0 * f.a_u) * xv + f.sigma_u * jnp.sqrt(4.0 * f.a_u) * nv
    xw_new = (1.0 - 2.0 * f.a_w) * xw + f.sigma_w * jnp.sqrt(4.0 * f.a_w) * nw
    xp_new = (1.0 - f.a_p) * xp + f.sigma_p * jnp.sqrt(2.0 * f.a_p) * np_
    xq_new = (1.0 - f.a_q) * xq + f.gain_q * (xw_new - xw)
    xr_new = (1.0 - f.a_r) * xr + f.gain_r * (xv_new - xv)
    return jnp.stack([xu_new, xv_new, xw_new, xp_new, xq_new, xr_new])


def stationary_pair_cholesky(a, b, gain):
    """Cholesky factor (l11, l21, l22) of the stationary covariance of a filter pair with unit
    intensity: x' = (1 - 2a) x + sqrt(4a) n and y' = (1 - b) y + gain (x' - x).

    Closed form of the discrete Lyapunov equation P = A P A^T + B B^T, simplified so that no
    difference of nearly equal numbers is taken (a ~ 3e-4 at the paper's airspeed and altitude).
    """
    p11 = 1.0 / (1.0 - a)
    p12 = 2.0 * gain * a / ((1.0 - a) * (2.0 * a + b - 2.0 * a * b))
    d = -2.0 * a * gain  # gain (c - 1): how y follows the old x
    p22 = (d**2 * p11 + 2.0 * d * (1.0 - b) * p12 + 4.0 * a * gain**2) / (b * (2.0 - b))
    l11 = jnp.sqrt(p11)
    l21 = p12 / l11
    return l11, l21, jnp.sqrt(jnp.maximum(p22 - l21**2, 0.0))


def stationary_factor(f: DrydenFilters):
    """L (6, 6) with L L^T the filter state's stationary covariance, in closed form: u and p
    are independent AR(1) channels, (v, r) and (w, q) correlated pairs (`stationary_pair_cholesky`;
    r and q are driven by the increments of v and w)."""
    l_vr = stationary_pair_cholesky(f.a_u, f.a_r, f.gain_r)
    l_wq = stationary_pair_cholesky(f.a_w, f.a_q, f.gain_q)
    factor = jnp.zeros((6, 6), jnp.result_type(f.sigma_u))
    for (row, col), value in {
            (0, 0): f.sigma_u / jnp.sqrt(1.0 - 0.5 * f.a_u),
            (1, 1): f.sigma_u * l_vr[0], (5, 1): f.sigma_u * l_vr[1], (5, 5): f.sigma_u * l_vr[2],
            (2, 2): f.sigma_w * l_wq[0], (4, 2): f.sigma_w * l_wq[1], (4, 4): f.sigma_w * l_wq[2],
            (3, 3): f.sigma_p / jnp.sqrt(1.0 - 0.5 * f.a_p)}.items():
        factor = factor.at[row, col].set(value)
    return factor


def stationary_covariance(f: DrydenFilters):
    """The 6x6 stationary covariance of the filter state (u, v, w, p, q, r)."""
    factor = stationary_factor(f)
    return factor @ factor.T


def stationary_turbulence(normals, config: WindConfig, altitude, airspeed, span, dt):
    """Filter state (u, v, w, p, q, r) drawn from the filters' stationary distribution.

    ``normals`` are six unit normals. The filters are linear and Gaussian, so their state after
    a long run at constant altitude and airspeed is Gaussian with the covariance that solves the
    discrete Lyapunov equation (`stationary_factor`). This is the state the paper's JSBSim
    1.1.13 episodes started in, since it never reset its filters. Zero where there is no
    turbulence or no airspeed.
    """
    moving = airspeed > 0.0
    f = dryden_filters(config, altitude, jnp.where(moving, airspeed, 1.0), span, dt)
    return jnp.where(moving, stationary_factor(f) @ normals, 0.0)


def turbulence_to_frames(xi, heading, ned_to_body):
    """Linear turbulence in NED [m/s] and angular turbulence in body axes [rad/s]."""
    c, s = jnp.cos(heading), jnp.sin(heading)
    linear = jnp.stack([c * xi[0] + s * xi[1], -s * xi[0] + c * xi[1], xi[2]])
    angular = jnp.stack([c * xi[3] + s * xi[4], -s * xi[3] + c * xi[4], xi[5]])
    return linear, ned_to_body @ angular
