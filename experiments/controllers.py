"""Controllers the experiments know, and how each is obtained (PID: given; agents: trained).

A `Controller` turns (variant, preset, training EnvParams, seeds) into a policy and a batch of
policy parameters with a leading seed axis, ready for `x8jax.evaluate`. Training code registers
its controller here.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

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


# PPO and SAC: the sweep's preset names are the configs' presets. The paper's seed numbers
# name the first five models' PRNG keys (another framework's random streams cannot be matched).
MODEL_FREE_SEEDS = (1, 2164, 2989, 4508, 6930)
POLICY_DIR = os.environ.get("X8JAX_POLICY_DIR", os.path.join("results", "policies"))


def model_free_seed(i: int) -> int:
    return MODEL_FREE_SEEDS[i] if i < len(MODEL_FREE_SEEDS) else 10_000 + i


def build_model_free(algo, variant, preset, train_params, seeds, progress):
    """PPO or SAC trained on ``seeds`` seeds in one program: caps sets lambda 0.05, avp trains
    on the AVP reward with the paper's clips for the agent. The trained policies are saved
    (with their config) under POLICY_DIR; extras record budget, time and throughput."""
    from x8jax.agents import checkpoint, ppo, sac
    from x8jax.agents.common import run_training
    from x8jax.scenarios import AVP_CLIPS, AVP_CLIPS_PPO

    module, config_type, clips = {"ppo": (ppo, ppo.PPOConfig, AVP_CLIPS_PPO),
                                  "sac": (sac, sac.SACConfig, AVP_CLIPS)}[algo]
    config = config_type.preset(preset, **({"caps_lambda": 0.05} if variant == "caps" else {}))
    if variant == "avp":
        train_params = train_params.replace(
            reward_clips=jnp.asarray(clips, train_params.reward_clips.dtype))
    seed_values = [model_free_seed(i) for i in range(seeds)]
    trainer = module.make_trainer(config, train_params)
    steps = trainer.env_steps_init + trainer.num_iterations * trainer.env_steps_per_iteration
    progress(f"  {algo}/{variant}: preset {preset}, {steps:,} env steps x {seeds} seed(s) in "
             f"one program")
    result, timing = run_training(trainer, jnp.stack([jax.random.PRNGKey(s) for s in seed_values]),
                                  progress=progress, label=f"  {algo}/{variant}")
    returns = np.asarray(result["metrics"]["episode_return"])[:, -5:]
    extras = {"train_seeds": seed_values, "train_env_steps": timing["env_steps_per_model"],
              "train_seconds": timing["train_seconds"],
              "train_env_steps_per_s": timing["env_steps_per_s"],
              "train_reward_clips": np.asarray(train_params.reward_clips).tolist(),
              "final_train_return": (float(np.nanmean(returns))
                                     if np.isfinite(returns).any() else None)}
    path = os.path.join(POLICY_DIR, f"{algo}-{variant}-{preset}-{seeds}seeds")
    checkpoint.save_policy(path, algo, config, result["policy_params"],
                           {"variant": variant, **extras})
    progress(f"  {algo}/{variant}: trained in {timing['train_seconds']:.0f} s "
             f"({timing['env_steps_per_s']:,.0f} env-steps/s), saved to {path}")
    return module.POLICY, result["policy_params"], {**extras, "policy_path": path}


CONTROLLERS = {
    "pid": Controller("pid", ("base",), trained=False, build=build_pid),
    "ppo": Controller("ppo", ("base", "caps", "avp"), trained=True,
                      build=functools.partial(build_model_free, "ppo")),
    "sac": Controller("sac", ("base", "caps", "avp"), trained=True,
                      build=functools.partial(build_model_free, "sac")),
    "tdmpc2": Controller("tdmpc2", ("base", "avp", "caps"), trained=True, build=build_tdmpc2),
}


def get_controller(name: str) -> Controller:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown algorithm {name!r}; choose from {sorted(CONTROLLERS)}")
    return CONTROLLERS[name]
