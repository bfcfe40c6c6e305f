"""Named sweeps: each expands to runs; a run trains one controller once and evaluates it.

A run = (controller, variant, training scenario) trained with a preset on a batch of seeds in
one program, then evaluated on a list of (scenario, level, refs) settings.

* ``pid``: the PID everywhere the paper evaluated it.
* ``nominal`` (Table 5): each controller trained and flown without wind (``--variants`` adds
  variants beyond ``base``, ours included: ``--variants gru`` trains PPO with a GRU).
* ``smoothing`` (Table 6): each algorithm's table variants (base, CAPS and AVP for PPO and SAC;
  base and AVP for TD-MPC2).
* ``turbulence`` (Figure 4) / ``gusts`` (Figure 5): each algorithm's wind variant (PPO and SAC
  with CAPS, TD-MPC2 with AVP) trained on the wind mix, and the PID, flown on easy and medium at
  every level.
* ``paper``: all of the above, each distinct run trained once.
* ``robustness`` (ours, beyond the paper): each algorithm's wind variant as the paper's MLP and,
  where it declares them, with observation history (``hist-``) and a GRU (``gru-``), each trained
  on the gust mix and on randomised airframes (``airframe_mix``), plus the MLP trained without
  wind and the PID; all flown without wind, under gusts and turbulence at every level and on
  perturbed airframes (``airframes``: light, moderate, severe).

The controllers are the entries of `x8jax.agents.registry` the paper flew (the PID and the
algorithms it trained), each with the variants it declares; those beyond the paper (LQR, oracle
MPPI, APG, and any registered from outside) run where ``--algos`` names them.
"""

from __future__ import annotations

import dataclasses

from experiments.paper_values import WIND_REFS
from x8jax.agents import registry
from x8jax.sim.wind import LEVELS
from x8jax.task.targets import REFERENCE_SETS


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


NO_WIND_EVALS = tuple(Evaluation("nominal", "off", refs) for refs in REFERENCE_SETS)
WIND_EVALS = {scenario: tuple(Evaluation(scenario, level, refs) for refs in WIND_REFS
                              for level in LEVELS) for scenario in ("turbulence", "gusts")}
AIRFRAME_EVALS = tuple(Evaluation("airframes", level, refs) for refs in WIND_REFS
                       for level in LEVELS[1:])  # "off" is the nominal airframe
ROBUSTNESS_EVALS = NO_WIND_EVALS + WIND_EVALS["gusts"] + WIND_EVALS["turbulence"] + AIRFRAME_EVALS
ROBUSTNESS_TRAINING = ("gusts_mix", "airframe_mix")
MEMORY_PREFIXES = ("", "hist-", "gru-")  # the MLP, observation history, GRU


def controllers(names):
    return [registry.get(name) for name in names]


def pid_runs(names, variants):
    del names, variants
    return [Run("pid", "base", "nominal",
                NO_WIND_EVALS + WIND_EVALS["turbulence"] + WIND_EVALS["gusts"])]


def nominal_runs(names, variants):
    runs = []
    for c in controllers(names):
        chosen = [v for v in c.variants if v in (variants or ("base",))]
        runs += [Run(c.name, v, "nominal", NO_WIND_EVALS) for v in chosen or ["base"]]
    return runs


def smoothing_runs(names, variants):
    del variants
    return [Run(c.name, v, "nominal", NO_WIND_EVALS) for c in controllers(names)
            for v in c.paper_table_variants]


def wind_runs(scenario):
    def runs(names, variants):
        del variants
        return [Run(c.name, c.wind_variant, f"{scenario}_mix" if c.trained else "nominal",
                    WIND_EVALS[scenario]) for c in controllers(names)]
    return runs


def robustness_runs(names, variants):
    """The PID, then per algorithm its wind variant's MLP trained without wind, and each of its
    memory forms trained on each of `ROBUSTNESS_TRAINING`; ``variants`` keeps only those named."""
    runs = [Run("pid", "base", "nominal", ROBUSTNESS_EVALS)] if "pid" in names else []
    for c in controllers(names):
        if not c.trained:
            continue
        forms = [f"{prefix}{c.wind_variant}" for prefix in MEMORY_PREFIXES
                 if f"{prefix}{c.wind_variant}" in c.variants]
        forms = [v for v in forms if variants is None or v in variants]
        if c.wind_variant in forms:  # the MLP without wind: what the mixes are compared with
            runs.append(Run(c.name, c.wind_variant, "nominal", ROBUSTNESS_EVALS))
        runs += [Run(c.name, v, train, ROBUSTNESS_EVALS) for v in forms
                 for train in ROBUSTNESS_TRAINING]
    return runs


def paper_runs(names, variants):
    """Every run of the paper's sweeps; a run shared by two sweeps trains once."""
    merged = {}
    for sweep in ("nominal", "smoothing", "turbulence", "gusts"):
        for run in SWEEPS[sweep](names, variants):
            key = (run.controller, run.variant, run.train_scenario)
            evals = merged.get(key, ())
            merged[key] = evals + tuple(e for e in run.evaluations if e not in evals)
    return [Run(*key, evals) for key, evals in merged.items()]


SWEEPS = {"pid": pid_runs, "nominal": nominal_runs, "smoothing": smoothing_runs,
          "turbulence": wind_runs("turbulence"), "gusts": wind_runs("gusts"),
          "paper": paper_runs, "robustness": robustness_runs}
# The controllers a sweep runs unless --algos names others (the paper's, by default).
DEFAULT_ALGOS = {"robustness": ("pid", "ppo")}


def expand(sweep: str, algos=None, variants=None) -> list:
    """The runs of a sweep for the controllers ``algos`` (default: `DEFAULT_ALGOS` or the
    paper's), kept to
    ``variants`` where given."""
    if sweep not in SWEEPS:
        raise ValueError(f"unknown sweep {sweep!r}; choose one of {sorted(SWEEPS)}")
    names = tuple(algos) if algos else DEFAULT_ALGOS.get(sweep, registry.paper_names())
    controllers(names)  # unknown names are errors that list what exists
    known_variants = sorted({v for c in controllers(registry.names()) for v in c.variants})
    for v in variants or ():
        if v not in known_variants:
            raise ValueError(f"unknown variant {v!r}; choose from {known_variants}")
    runs = [r for r in SWEEPS[sweep](names, variants)
            if (sweep != "pid" or r.controller in names)
            and (variants is None or r.variant in variants or sweep == "pid")]
    if not runs:
        raise ValueError(f"sweep {sweep!r} has no run for algos={algos} variants={variants}")
    return runs
