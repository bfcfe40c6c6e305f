"""Fly a scenario in both simulators and measure how far apart they are.

Trace scenarios compare x8jax and JSBSim frame by frame (largest absolute error per state over
the 20 s). ``turbulence_stats`` compares ensembles: JSBSim over several seeds, x8jax over its
own ``jax.random`` normals, both against the discrete Dryden forms JSBSim integrates; and
x8jax's stationary start (the filters drawn from their stationary law, as the paper's episodes
began in JSBSim 1.1.13's developed turbulence) against JSBSim after a long burn-in.

Earth modes: ``flat`` flies JSBSim over the nearly flat planet and gives x8jax that planet's
gravity at 600 m (`X8Params.gravity`); ``wgs84`` flies JSBSim's rotating WGS84 Earth against the
x8jax parameters exactly as the environment uses them (g = 9.80665).
"""

from __future__ import annotations

import dataclasses
import tempfile
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from x8jax.sim.params import FT, X8Params
from x8jax.task.env import AttitudeEnv
from x8jax.sim.wind import turbulence_scales
from validation.jsbsim_model import check_earth, flat_planet_gravity, write_aircraft
from validation.jsbsim_rng import turbulence_normals
from validation.runner import (DT, ENV, INITIAL_ALTITUDE, STATES, fly_jax, fly_jsbsim, load_x8,
                               make_plan, start_jsbsim)
from validation.scenarios import STEPS, Scenario

ANGLES = ("phi", "psi")  # wrapped before differencing (theta lives in [-pi/2, pi/2])
WGS84_ROTATION = 7.292115e-5  # rad/s, the rotation rate of JSBSim's default Earth
CHANNELS = ("u", "v", "w")  # linear turbulence channels
LAGS = (0.05, 0.1, 0.25, 0.5, 1.0)  # s, autocorrelation lags reported
BURN_IN_STEPS = 10000  # 100 s of JSBSim before its developed turbulence is measured (3.4 tau_u)
LEVEL_PITCH_DEG = 2.3  # the PID's pitch target that holds 600 m in a horizontal wind (x8jax:
#                        within 6 m over 120 s), so the burn-in ends where the episodes start


def earth_params(p: X8Params, earth: str) -> X8Params:
    """The x8jax parameters flown against JSBSim over ``earth``."""
    check_earth(earth)
    return p.replace(gravity=flat_planet_gravity(INITIAL_ALTITUDE)) if earth == "flat" else p


def angle_difference(a, b) -> np.ndarray:
    return np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b))))


def max_abs_errors(a: dict, b: dict) -> dict:
    """Largest |a - b| per state over the flight (angles wrapped to (-pi, pi])."""
    out = {}
    for name in STATES:
        d = angle_difference(a[name], b[name]) if name in ANGLES else a[name] - b[name]
        out[name] = float(np.max(np.abs(d)))
    return out


@dataclass
class TraceResult:
    scenario: Scenario
    earth: str
    jax: dict
    jsbsim: dict
    max_abs_err: dict
    extra: dict = field(default_factory=dict)


def scenario_normals(s: Scenario, steps: int):
    """JSBSim's own normals for a turbulent scenario (turbulence starts after run_ic)."""
    return turbulence_normals(s.seed, steps, skipped_frames=0) if s.turbulent else None


def run_trace(s: Scenario, earth: str, steps: int = STEPS) -> TraceResult:
    """Fly a trace scenario in both simulators and compare them."""
    plan = s.plan(scenario_normals(s, steps), steps)
    a = fly_jax(earth_params(s.params, earth), plan)
    b = fly_jsbsim(s.params, plan, earth)
    return TraceResult(s, earth, a, b, max_abs_errors(a, b))


def effective_gravity_wgs84(p: X8Params) -> float:
    """JSBSim's gravitation minus the centripetal acceleration at the start point (lat 0)."""
    with tempfile.TemporaryDirectory(prefix="x8jsbsim-") as root:
        fdm = load_x8(write_aircraft(p, root, "wgs84"))
        start_jsbsim(fdm, make_plan(1, inputs=np.zeros((1, 3))))
        gravitation = fdm["accelerations/gravity-ft_sec2"] * FT
        radius = fdm["position/radius-to-vehicle-ft"] * FT
    return gravitation - WGS84_ROTATION**2 * radius


# --- turbulence in distribution -----------------------------------------------------------------

def turbulence_channels(trace: dict, plan) -> np.ndarray:
    """(frames, 3) linear turbulence (u, v, w) recovered from the total wind [m/s]."""
    steady = np.asarray(plan.steady_ned, float)
    heading = float(plan.wind_config().turbulence_heading)
    n = trace["wind_n"] - steady[0]
    e = trace["wind_e"] - steady[1]
    c, s = np.cos(heading), np.sin(heading)
    channels = np.stack([c * n - s * e, s * n + c * e, trace["wind_d"] - steady[2]], axis=-1)
    channels[0] = 0.0  # the initial frame is still air: no wind and no turbulence yet
    return channels


def dryden_reference(plan, airspeed: np.ndarray, altitude: np.ndarray) -> dict:
    """What JSBSim's discrete Milspec filters give from rest along the flown conditions.

    ``airspeed`` and ``altitude`` (frames,) are the ensemble means after each frame; the
    variance is propagated through the first-order recursions frame by frame. Returns the RMS
    over the flight, the RMS after each frame and the autocorrelation at LAGS at the
    conditions of the second half.
    """
    config = plan.wind_config()
    l_u, l_w, s_u, s_w = (np.asarray(x) for x in turbulence_scales(jnp.asarray(altitude), config))
    half = len(airspeed) // 2
    out = {}
    for name, length, sigma, factor in (("u", l_u, s_u, 1.0), ("v", l_u, s_u, 2.0),
                                         ("w", l_w, s_w, 2.0)):
        a = DT * airspeed / length
        phi = 1.0 - factor * a
        variance, v = np.empty_like(a), 0.0
        for k in range(len(a)):
            v = phi[k] ** 2 * v + sigma[k] ** 2 * 2.0 * factor * a[k]
            variance[k] = v
        phi_late = float(np.mean(phi[half:]))
        out[name] = {"rms": float(np.sqrt(variance.mean())), "rms_time": np.sqrt(variance),
                     "acf": [phi_late ** round(lag / DT) for lag in LAGS]}
    return out


def ensemble_statistics(channels: np.ndarray) -> dict:
    """(episodes, frames, 3) turbulence -> RMS per channel (and its standard error over
    episodes) and autocorrelation at LAGS over the second half of the flights."""
    frames = channels.shape[1]
    half = channels[:, frames // 2:]
    out = {}
    for i, name in enumerate(CHANNELS):
        x = half[..., i]
        var0 = np.mean(x * x)
        acf = [float(np.mean(x[:, round(lag / DT):] * x[:, :x.shape[1] - round(lag / DT)]) / var0)
               for lag in LAGS]
        mean_square = np.mean(channels[:, 1:, i] ** 2, axis=1)  # per episode
        rms = float(np.sqrt(mean_square.mean()))
        se = float(mean_square.std(ddof=1) / np.sqrt(len(mean_square)) / (2.0 * rms))
        out[name] = {"rms": rms, "rms_se": se, "acf": acf}
    return out


def ensemble_state_spread(traces: list) -> dict:
    """Standard deviation of each state over episodes and frames."""
    return {name: float(np.std(np.stack([t[name] for t in traces]))) for name in STATES}


@dataclass
class StatsResult:
    scenario: Scenario
    earth: str
    jax: dict  # turbulence statistics of the x8jax ensemble
    jsbsim: dict  # ... of the JSBSim ensemble
    dryden: dict  # the discrete Dryden forms
    max_abs_err: dict  # |std_jax - std_jsbsim| per state
    jax_rms_time: np.ndarray  # (frames, 3) ensemble RMS against time
    jsbsim_rms_time: np.ndarray
    episodes: tuple  # (x8jax, JSBSim)
    developed: dict | None = None  # stationary start against JSBSim after a burn-in (flat only)


def jsbsim_seed_list(seed: int, count: int) -> list[int]:
    """``count`` scattered 31-bit seeds. Consecutive small seeds would not do: minstd_rand0's
    stream of seed k is k times that of seed 1 (mod 2^31 - 1), so their normals are dependent."""
    return [int(x) for x in np.random.default_rng(seed).integers(1, 2**31 - 1, count)]


def stationary_starts(plan, p: X8Params, key, episodes: int) -> np.ndarray:
    """(episodes, 6) filter states drawn as `AttitudeEnv.reset` draws a stationary start."""
    params = ENV.replace(x8=p, turbulence=True)
    draw = lambda k: AttitudeEnv().initial_turbulence(k, plan.wind_config(), params)
    return np.asarray(jax.jit(jax.vmap(draw))(jax.random.split(key, episodes)))


def level_flight(s: Scenario) -> Scenario:
    """``s`` with its steady wind made horizontal and a pitch target that holds the altitude:
    the turbulence scales depend on altitude, and the scenario's own wind (a cube draw with a
    4.5 m/s downward part) would take the X8 down 350 m during a long burn-in."""
    horizontal = (s.wind_direction[0], s.wind_direction[1], 0.0)
    return dataclasses.replace(s, wind_direction=horizontal,
                               target_deg=(s.target_deg[0], LEVEL_PITCH_DEG))


def developed_statistics(s: Scenario, p: X8Params, jsbsim_seeds: int, jax_episodes: int,
                         steps: int = STEPS, burn_in: int = BURN_IN_STEPS) -> dict:
    """x8jax episodes started stationary against the last ``steps`` frames of JSBSim flights
    of ``burn_in + steps`` frames (JSBSim >= 1.2 starts its filters at zero), both in
    `level_flight` of ``s``."""
    s = level_flight(s)
    jsb, altitudes = [], []
    for seed in jsbsim_seed_list(s.seed + 1, jsbsim_seeds):
        plan = dataclasses.replace(s, seed=seed).plan(None, burn_in + steps)
        trace = fly_jsbsim(s.params, plan)
        jsb.append(turbulence_channels(trace, plan)[burn_in:])
        altitudes.append(trace["h"][burn_in:])
    plan = s.plan(None, steps)
    key_normals, key_starts = jax.random.split(jax.random.PRNGKey(s.seed + 1))
    normals = jax.random.normal(key_normals, (jax_episodes, steps, 4), plan.inputs.dtype)
    starts = stationary_starts(plan, p, key_starts, jax_episodes)
    ours = np.stack([turbulence_channels(fly_jax(p, plan.replace(
        normals=n, turbulence_start=x)), plan) for n, x in zip(normals, starts)])
    return {"jax_stationary": ensemble_statistics(ours),
            "jsbsim_developed": ensemble_statistics(np.stack(jsb)),
            "episodes": (jax_episodes, jsbsim_seeds), "burn_in_s": burn_in * DT,
            "jsbsim_altitude_range": (float(np.min(altitudes)), float(np.max(altitudes)))}


def run_stats(s: Scenario, earth: str, jsbsim_seeds: int, jax_episodes: int,
              steps: int = STEPS, developed_seeds: int = 0) -> StatsResult:
    """Ensembles of ``s``: JSBSim over scattered seeds, x8jax over its own jax.random normals;
    over the flat Earth with ``developed_seeds`` > 0 also `developed_statistics`."""
    p = earth_params(s.params, earth)
    jsb_traces, jsb_channels = [], []
    for seed in jsbsim_seed_list(s.seed, jsbsim_seeds):
        plan = dataclasses.replace(s, seed=seed).plan(None, steps)
        trace = fly_jsbsim(s.params, plan, earth)
        jsb_traces.append(trace)
        jsb_channels.append(turbulence_channels(trace, plan))
    plan = s.plan(None, steps)
    normals = jax.random.normal(jax.random.PRNGKey(s.seed), (jax_episodes, steps, 4),
                                plan.inputs.dtype)
    # One compiled flight, episode after episode: cheaper here than compiling a vmapped one.
    jax_traces = [fly_jax(p, plan.replace(normals=n)) for n in normals]
    jax_channels = np.stack([turbulence_channels(t, plan) for t in jax_traces])
    jsb_channels = np.stack(jsb_channels)
    mean = {k: np.mean([t[k][1:] for t in jax_traces], axis=0) for k in ("Va", "h")}
    spread_jax, spread_jsb = ensemble_state_spread(jax_traces), ensemble_state_spread(jsb_traces)
    return StatsResult(
        scenario=s, earth=earth, jax=ensemble_statistics(jax_channels),
        jsbsim=ensemble_statistics(jsb_channels),
        dryden=dryden_reference(plan, mean["Va"], mean["h"]),
        max_abs_err={k: abs(spread_jax[k] - spread_jsb[k]) for k in STATES},
        jax_rms_time=np.sqrt(np.mean(jax_channels**2, axis=0)),
        jsbsim_rms_time=np.sqrt(np.mean(jsb_channels**2, axis=0)),
        episodes=(jax_episodes, jsbsim_seeds),
        developed=(developed_statistics(s, p, developed_seeds, jax_episodes, steps)
                   if developed_seeds and earth == "flat" else None))
