"""Controllers the experiments know, and how each is obtained (PID: given; agents: trained).

A `Controller` turns (variant, preset, training EnvParams, seeds) into a policy and a batch of
policy parameters with a leading seed axis, ready for `x8jax.evaluate`. Training code registers
its controller here.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from x8jax import PID, PIDGains


@dataclasses.dataclass(frozen=True)
class Controller:
    name: str
    variants: tuple
    trained: bool
    # build(variant, preset, train_params, seeds, progress) -> (policy, params_batch, extras)
    build: Callable


def build_pid(variant, preset, train_params, seeds, progress):
    """The paper's PID: nothing to train, one "seed"."""
    del variant, preset, train_params, seeds, progress
    return PID, jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains()), {}


# TD-MPC2: the sweep's preset names map to the agent's presets; TDMPC2_OVERRIDES (field ->
# value) changes the chosen preset, e.g. a shorter budget: {"total_steps": 40_000}.
TDMPC2_PRESETS = {"quick": "small", "paper": "paper"}
TDMPC2_OVERRIDES: dict = {}


def build_tdmpc2(variant, preset, train_params, seeds, progress):
    """TD-MPC2 trained on ``seeds`` seeds vmapped; evaluated as the planner (no exploration).

    Extras: the budget, the training time and the policy prior flown alone on the no-wind easy
    and medium targets (its RMSE and actuation fluctuation: what CAPS acts on).
    """
    import time
    from x8jax import evaluate_policy, make_params
    from x8jax.agents import tdmpc2

    if preset not in TDMPC2_PRESETS:
        raise ValueError(f"unknown preset {preset!r} for tdmpc2; choose one of "
                         f"{sorted(TDMPC2_PRESETS)}")
    config = tdmpc2.get_config(TDMPC2_PRESETS[preset], variant, **TDMPC2_OVERRIDES)
    progress(f"  tdmpc2/{variant}: preset {TDMPC2_PRESETS[preset]}, {config.total_steps:,} steps "
             f"x {seeds} seed(s)")
    start = time.time()
    state, _ = tdmpc2.train_seeds(config, tdmpc2.train_params_for(variant, train_params),
                                  jax.random.split(jax.random.PRNGKey(0), seeds),
                                  progress=progress)
    train_seconds = time.time() - start
    prior = [evaluate_policy(tdmpc2.prior_policy(config), state.params, make_params("nominal"),
                             refs) for refs in ("easy", "medium")]
    extras = {"tdmpc2_preset": TDMPC2_PRESETS[preset], "train_steps": config.total_steps,
              "train_seconds": train_seconds,
              "prior_nominal_rmse": sum(m["rmse"] for m in prior) / 2,
              "prior_nominal_fluct": sum(m["fluct"] for m in prior) / 2}
    return tdmpc2.planner_policy(config), state.params, extras


CONTROLLERS = {
    "pid": Controller("pid", ("base",), trained=False, build=build_pid),
    "tdmpc2": Controller("tdmpc2", ("base", "avp", "caps"), trained=True, build=build_tdmpc2),
}


def get_controller(name: str) -> Controller:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown algorithm {name!r}; choose from {sorted(CONTROLLERS)}")
    return CONTROLLERS[name]
