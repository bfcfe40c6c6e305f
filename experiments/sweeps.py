"""Named sweeps: each expands to runs; a run trains one controller once and evaluates it.

A run = (controller, variant, training scenario) trained with a preset on a batch of seeds in
one program, then evaluated on a list of (scenario, level, refs) settings.
"""

from __future__ import annotations

import dataclasses

from experiments.controllers import get_controller

WIND_LEVELS = ("off", "light", "moderate", "severe")


@dataclasses.dataclass(frozen=True)
class Evaluation:
    scenario: str
    level: str
    refs: str


@dataclasses.dataclass(frozen=True)
class Run:
    controller: str
    variant: str
    train_scenario: str
    evaluations: tuple


NO_WIND_EVALS = tuple(Evaluation("nominal", "off", refs) for refs in ("easy", "medium", "hard"))
WIND_EVALS = {scenario: tuple(Evaluation(scenario, level, refs) for refs in ("easy", "medium")
                              for level in WIND_LEVELS) for scenario in ("turbulence", "gusts")}


def pid_sweep(algos, variants):
    del algos, variants
    return [Run("pid", "base", "nominal",
                NO_WIND_EVALS + WIND_EVALS["turbulence"] + WIND_EVALS["gusts"])]


def nominal_sweep(algos, variants):
    """The paper's Table 5/6 layout: each controller and variant trained and flown without wind."""
    controllers = [get_controller(a) for a in (algos or ("pid",))]
    known = {v for c in controllers for v in c.variants}
    for variant in variants or ():
        if variant not in known:
            raise ValueError(f"unknown variant {variant!r}; choose from {sorted(known)}")
    runs = []
    for c in controllers:
        chosen = [v for v in c.variants if variants is None or v in variants] or ["base"]
        runs += [Run(c.name, v, "nominal", NO_WIND_EVALS) for v in chosen
                 if v in c.variants]
    return runs


SWEEPS = {"pid": pid_sweep, "nominal": nominal_sweep}


def expand(sweep: str, algos=None, variants=None) -> list:
    if sweep not in SWEEPS:
        raise ValueError(f"unknown sweep {sweep!r}; choose one of {sorted(SWEEPS)}")
    return SWEEPS[sweep](algos, variants)
