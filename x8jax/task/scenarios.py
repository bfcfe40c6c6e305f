"""`make_params`: the paper's wind and training settings as EnvParams values.

Scenarios (``level`` is one of off, light, moderate, severe):

* ``nominal`` -- no wind.
* ``wind`` -- constant wind of the level's speed (7 / 15 / 23 m/s), random direction.
* ``turbulence`` -- a light (7 m/s) constant wind plus Milspec turbulence at the level, as the
  paper's Figure 4.
* ``gusts`` -- 1-cos gusts of the level's peak at steps 500 and 1500, no other wind (Figure 5).
* ``turbulence_mix`` -- training mix: turbulence level drawn uniformly per reset, constant wind
  U(0, 23) m/s, nominal targets (|phi| <= 45, |theta| <= 25 deg).
* ``gusts_mix`` -- training mix: gust peak U(0, 23) m/s per reset, nominal targets.

Airframe scenarios (`AIRFRAME_SCENARIOS`, beyond the paper, ours; see `x8jax.sim.airframes`), no wind
and the no-wind training targets:

* ``airframe_mix`` -- training mix: a perturbed airframe per reset at the full `airframes.RANGES`
  (``airframe_scale`` 1); level off.
* ``airframes`` -- evaluation on perturbed airframes at ``airframes.LEVEL_SCALE[level]`` of the
  ranges (off 0 = ``nominal``, light 0.5, moderate 1, severe 1.5: beyond the training ranges).
  The evaluation resets episode k with its own key, so each target flies its own airframe, the
  same for every controller evaluated with that key.

They are not among the paper's `SCENARIOS`, so no Gymnasium id names them (build them with
``AttitudeGymEnv(scenario="airframes", level=...)``). ``airframe_scale`` also works as an
override on any scenario (``make_params("gusts", "light", airframe_scale=0.5)``);
``randomize_airframe`` is derived from it as ``turbulence`` and ``gusts`` are from the wind.

Directions are drawn per episode with the cube rule unless given, one for the constant wind and
one for each gust. Turbulence filters start each episode in their stationary state and scale with the previous
frame's true airspeed, as the paper's JSBSim 1.1.13 did (it never reset them);
``turbulence_start="zero"`` and ``turbulence_airspeed="relative"`` give JSBSim >= 1.2's
behaviour. Any EnvParams or WindDistribution field can be overridden by keyword, e.g.
``make_params("gusts", "severe", gust_direction=(0, 1, 0), gust_steps=(300, 1200))``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from x8jax.sim.airframes import LEVEL_SCALE
from x8jax.task.env import TURBULENCE_STARTS, EnvParams, WindDistribution, check_switches
from x8jax.sim.params import DEG, x8_params
from x8jax.sim.wind import LEVEL_WIND_SPEED, LEVELS, level_index

SCENARIOS = ("nominal", "wind", "turbulence", "gusts", "turbulence_mix", "gusts_mix")
MIX_SCENARIOS = ("turbulence_mix", "gusts_mix")
AIRFRAME_SCENARIOS = ("airframe_mix", "airframes")  # ours; not among the paper's SCENARIOS
REWARDS = ("base", "avp")
AVP_CLIPS = (0.25, 0.25, 0.5)  # reward="avp"'s default clips; each agent declares its own
BASE_CLIPS = (0.5, 0.5, 0.0)
TRAINING_TARGET_RANGE = (60.0, 30.0)  # deg, phi and theta, no-wind training
NOMINAL_TARGET_RANGE = (45.0, 25.0)  # deg, the mixes


def one_hot_level(level: str):
    return jnp.zeros(4).at[level_index(level)].set(1.0)


def wind_distribution(scenario: str, level: str) -> WindDistribution:
    speed = float(LEVEL_WIND_SPEED[level_index(level)])
    fixed = lambda v: jnp.array([v, v])
    if scenario in ("nominal",) + AIRFRAME_SCENARIOS:
        return WindDistribution()
    if scenario == "wind":
        return WindDistribution(steady_speed=fixed(speed))
    if scenario == "turbulence":
        return WindDistribution(steady_speed=fixed(float(LEVEL_WIND_SPEED[1])),
                                turbulence_levels=one_hot_level(level))
    if scenario == "gusts":
        return WindDistribution(gust_peak=fixed(speed))
    if scenario == "turbulence_mix":
        return WindDistribution(steady_speed=jnp.array([0.0, 23.0]),
                                turbulence_levels=jnp.full(4, 0.25))
    if scenario == "gusts_mix":
        return WindDistribution(gust_peak=jnp.array([0.0, 23.0]))
    raise ValueError(f"unknown scenario {scenario!r}; choose one of "
                     f"{SCENARIOS + AIRFRAME_SCENARIOS}")


def airframe_scale(scenario: str, level: str) -> float:
    """The scenario's airframe randomisation scale (0: the nominal airframe)."""
    if scenario == "airframe_mix":
        return 1.0
    return LEVEL_SCALE[level] if scenario == "airframes" else 0.0


def make_params(scenario: str = "nominal", level: str = "off", *, variant: str = "icinco",
                rate_limit: bool = False, reward: str = "base", reward_clips=None,
                integrator: str = "jsbsim", **overrides) -> EnvParams:
    """EnvParams for a scenario at a wind (or airframe) level (see the module docstring)."""
    if scenario not in SCENARIOS + AIRFRAME_SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of "
                         f"{SCENARIOS + AIRFRAME_SCENARIOS}")
    if level not in LEVELS:
        raise ValueError(f"unknown wind level {level!r}; choose one of {LEVELS}")
    if scenario in MIX_SCENARIOS and level != "off":
        raise ValueError(f"scenario {scenario!r} draws its level per reset; leave level at 'off', "
                         f"got {level!r}")
    if scenario == "airframe_mix" and level != "off":
        raise ValueError(f"scenario 'airframe_mix' draws an airframe per reset at the full "
                         f"ranges; leave level at 'off', got {level!r} (the levels are the "
                         f"'airframes' evaluation's)")
    if reward not in REWARDS:
        raise ValueError(f"unknown reward {reward!r}; choose one of {REWARDS}")
    if reward_clips is None:
        reward_clips = BASE_CLIPS if reward == "base" else AVP_CLIPS
    reward_clips = jnp.asarray(reward_clips, dtype=jnp.zeros(()).dtype)
    if reward_clips.shape != (3,):
        raise ValueError(f"reward_clips must be (c_phi, c_theta, c_delta), got {reward_clips}")

    wind = wind_distribution(scenario, level)
    wind_fields = set(WindDistribution.__dataclass_fields__)
    wind_overrides = {k: overrides.pop(k) for k in list(overrides) if k in wind_fields}
    start = wind_overrides.get("turbulence_start", wind.turbulence_start)
    if start not in TURBULENCE_STARTS:
        raise ValueError(f"unknown turbulence_start {start!r}; choose one of {TURBULENCE_STARTS}")
    wind = wind.replace(**{k: v if isinstance(v, str) else jnp.asarray(v)
                           for k, v in wind_overrides.items()})
    unknown = set(overrides) - set(EnvParams.__dataclass_fields__)
    if unknown:
        raise ValueError(f"unknown parameters {sorted(unknown)}; EnvParams fields are "
                         f"{sorted(EnvParams.__dataclass_fields__)}, WindDistribution fields "
                         f"{sorted(wind_fields)}")

    phi_max, theta_max = (NOMINAL_TARGET_RANGE if scenario in MIX_SCENARIOS
                          else TRAINING_TARGET_RANGE)
    limits = jnp.array([phi_max, theta_max]) * DEG
    has_turbulence = bool(jnp.any(wind.turbulence_levels[1:] > 0))
    has_gusts = bool(jnp.any(wind.gust_peak > 0))
    scale = overrides.pop("airframe_scale", airframe_scale(scenario, level))
    params = EnvParams(x8=x8_params(variant, rate_limit), wind=wind, target_low=-limits,
                       target_high=limits, reward_clips=reward_clips, integrator=integrator,
                       turbulence=has_turbulence, gusts=has_gusts, airframe_scale=scale,
                       randomize_airframe=bool(np.any(np.asarray(scale) > 0))
                       ).replace(**overrides)
    check_switches(params)
    check_positive(params)
    return params


POSITIVE_SETTINGS = ("dt", "max_steps", "initial_altitude", "initial_airspeed", "max_rate",
                     "max_airspeed_kmh", "airspeed_ref_kmh")


def check_positive(params: EnvParams) -> None:
    """Raise on a setting that must be positive and is not (time step, episode length, initial
    altitude and airspeed, the bounds, the held airspeed)."""
    for name in POSITIVE_SETTINGS:
        value = np.asarray(getattr(params, name))
        if not np.all(value > 0):
            raise ValueError(f"{name} must be positive, got {value.tolist()}")


def fixed_target(params: EnvParams, target) -> EnvParams:
    """The same settings with every episode flying ``target`` = (phi_ref, theta_ref) [rad]."""
    target = jnp.asarray(target)
    return params.replace(target_low=target, target_high=target)
