"""The validation scenarios: 20 s flights that x8jax and JSBSim both fly.

Kinds (``Scenario.kind``):

* ``open_loop`` -- aileron and elevator doublets and steps, throttle at its trim value;
* ``pid`` -- the paper's PID tracking easy, medium and hard targets of its evaluation sets;
* ``wind`` -- PID under a constant wind, several directions, light to severe;
* ``gust`` -- PID under the 1-cos gusts at steps 500 and 1500, each level, several directions;
* ``turbulence_trace`` -- PID under Milspec turbulence (plus the light constant wind of the
  paper's turbulence scenario), the JAX filters driven by JSBSim's own normal deviates;
* ``turbulence_stats`` -- the same settings over several seeds, JAX with its own ``jax.random``
  stream: compared in distribution, not trace by trace.

Variants (``Scenario.variant``): ``icinco`` (the paper's X8), ``icinco-rate-limited`` (200 deg/s
after the filter), ``gryte`` (Gryte et al. 2018) and ``gryte-rate-limited``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from x8jax.sim.params import X8Params, x8_params
from x8jax.task.targets import targets_deg
from x8jax.sim.wind import (LEVEL_EXCEEDANCE_ROW, LEVEL_TURBULENCE_W20, LEVEL_WIND_SPEED, LEVELS,
                            level_index)
from validation.runner import DT, ENV, make_plan, Plan

KINDS = ("open_loop", "pid", "wind", "gust", "turbulence_trace", "turbulence_stats")
VARIANTS = {
    "icinco": dict(variant="icinco"),
    "icinco-rate-limited": dict(variant="icinco", rate_limit=True),
    "gryte": dict(variant="gryte"),
    "gryte-rate-limited": dict(variant="gryte", rate_limit=True),
}
DURATION = 20.0  # s
STEPS = int(round(DURATION / DT))
GUST_STEPS = (500, 1500)


def variant_params(variant: str) -> X8Params:
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; choose one of {tuple(VARIANTS)}")
    return x8_params(**VARIANTS[variant])


def open_loop_inputs(profile: str, steps: int = STEPS) -> np.ndarray:
    """(steps, 3) aileron, elevator, throttle: a doublet or a step from t = 1 s, trim throttle."""
    inputs = np.zeros((steps, 3))
    inputs[:, 2] = ENV.trim_throttle
    surface, shape, amplitude = PROFILES[profile]
    start, second = int(1.0 / DT), int(1.0 / DT)
    if shape == "doublet":
        inputs[start:start + second, surface] = amplitude
        inputs[start + second:start + 2 * second, surface] = -amplitude
    else:
        inputs[start:, surface] = amplitude
    return inputs


# name: (channel 0 aileron / 1 elevator, shape, command amplitude in [-1, 1])
PROFILES = {
    "aileron_doublet": (0, "doublet", 0.2),
    "elevator_doublet": (1, "doublet", 0.2),
    "aileron_step": (0, "step", 0.02),
    "elevator_step": (1, "step", -0.1),
}


def unit(direction) -> np.ndarray:
    d = np.asarray(direction, float)
    return d / np.linalg.norm(d)


@dataclass(frozen=True)
class Scenario:
    name: str
    kind: str
    variant: str = "icinco"
    profile: str | None = None  # open loop: a PROFILES key
    target_deg: tuple | None = None  # closed loop: (phi_ref, theta_ref)
    wind_level: str = "off"  # constant wind speed of this level ...
    wind_direction: tuple = (1.0, 0.0, 0.0)  # ... toward this NED direction
    gust_level: str = "off"
    gust_direction: tuple = (0.0, 0.0, -1.0)
    turbulence_level: str = "off"
    seed: int = 1  # JSBSim's atmosphere/randomseed (turbulence_stats: seeds the seed lists)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown kind {self.kind!r}; choose one of {KINDS}")
        variant_params(self.variant)
        for level in (self.wind_level, self.gust_level, self.turbulence_level):
            level_index(level)
        if (self.profile is None) == (self.target_deg is None):
            raise ValueError(f"scenario {self.name!r} needs a profile or a target, not both")
        if self.profile is not None and self.profile not in PROFILES:
            raise ValueError(f"unknown profile {self.profile!r}; choose one of {tuple(PROFILES)}")

    @property
    def params(self) -> X8Params:
        return variant_params(self.variant)

    @property
    def turbulent(self) -> bool:
        return self.turbulence_level != "off"

    def plan(self, normals=None, steps: int = STEPS) -> Plan:
        """The flight plan; ``normals`` (steps, 4) drive the JAX turbulence."""
        steady = LEVEL_WIND_SPEED[level_index(self.wind_level)] * unit(self.wind_direction)
        gust = LEVEL_WIND_SPEED[level_index(self.gust_level)] * unit(self.gust_direction)
        level = level_index(self.turbulence_level)
        common = dict(steady_ned=steady, gust_ned=gust, gust_steps=GUST_STEPS,
                      turbulence_w20=LEVEL_TURBULENCE_W20[level],
                      turbulence_row=int(LEVEL_EXCEEDANCE_ROW[level]), normals=normals,
                      seed=self.seed)
        if self.profile is not None:
            return make_plan(steps, inputs=open_loop_inputs(self.profile, steps), **common)
        return make_plan(steps, target=np.deg2rad(self.target_deg), **common)


def target(refs: str, index: int) -> tuple:
    return tuple(float(x) for x in targets_deg(refs)[index])


# Directions toward which the air moves (NED); the X8 starts flying north.
HEAD, TAIL, FROM_WEST, UP = (-1, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, -1)
OBLIQUE, OBLIQUE_UP = (0.3, -0.8, 0.5), (-0.5, 0.5, -0.7)
TURBULENCE_WIND = (0.6, -0.48, 0.64)  # light wind of the turbulence scenario, one cube draw
CRUISE = target("easy", 3)  # (6.49, 5.47) deg, the target flown under wind


def all_scenarios() -> list[Scenario]:
    s = [Scenario(f"open_loop_{name}", "open_loop", profile=name) for name in PROFILES]
    for refs, index in (("easy", 0), ("easy", 7), ("medium", 0), ("medium", 5), ("hard", 0),
                        ("hard", 5)):
        s.append(Scenario(f"pid_{refs}_{index}", "pid", target_deg=target(refs, index)))
    for level, name, direction in (("light", "head", HEAD), ("light", "from_west", FROM_WEST),
                                   ("moderate", "tail", TAIL), ("moderate", "oblique", OBLIQUE),
                                   ("severe", "head", HEAD),
                                   ("severe", "oblique_up", OBLIQUE_UP)):
        s.append(Scenario(f"wind_{level}_{name}", "wind", target_deg=CRUISE, wind_level=level,
                          wind_direction=direction))
    for level, name, direction in (("light", "up", UP), ("light", "side", FROM_WEST),
                                   ("moderate", "head", HEAD), ("moderate", "oblique", OBLIQUE),
                                   ("severe", "up", UP), ("severe", "oblique_up", OBLIQUE_UP)):
        s.append(Scenario(f"gust_{level}_{name}", "gust", target_deg=CRUISE, gust_level=level,
                          gust_direction=direction))
    for seed, level in enumerate(LEVELS[1:], start=11):
        s.append(Scenario(f"turbulence_trace_{level}", "turbulence_trace", target_deg=CRUISE,
                          wind_level="light", wind_direction=TURBULENCE_WIND,
                          turbulence_level=level, seed=seed))
    for seed, level in enumerate(LEVELS[1:], start=21):
        s.append(Scenario(f"turbulence_stats_{level}", "turbulence_stats", target_deg=CRUISE,
                          wind_level="light", wind_direction=TURBULENCE_WIND,
                          turbulence_level=level, seed=seed))
    for variant in ("icinco-rate-limited", "gryte", "gryte-rate-limited"):
        s.append(Scenario(f"{variant}_elevator_doublet", "open_loop", variant=variant,
                          profile="elevator_doublet"))
        s.append(Scenario(f"{variant}_pid_hard_0", "pid", variant=variant,
                          target_deg=target("hard", 0)))
    return s


QUICK = ("open_loop_aileron_doublet", "pid_medium_0", "wind_moderate_oblique",
         "gust_severe_up", "turbulence_trace_moderate", "turbulence_stats_moderate",
         "icinco-rate-limited_pid_hard_0", "gryte_elevator_doublet")


def scenarios(quick: bool = False) -> list[Scenario]:
    everything = all_scenarios()
    if not quick:
        return everything
    chosen = [s for s in everything if s.name in QUICK]
    assert len(chosen) == len(QUICK)
    return chosen
