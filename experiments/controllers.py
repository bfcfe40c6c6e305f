"""Controllers the experiments know, and how each is obtained (PID: given; agents: trained).

A `Controller` has three parts: ``setup(variant, preset, train_params, n_seeds)`` fixes
everything that determines the result (config, training EnvParams, seeds) as a `Setup`, whose
`fingerprint` keys the stored records; ``train(setup, variant, run_dir, progress)`` trains every
seed in one program and returns the parameter batch (leading seed axis), extras for the records
and learning curves; ``policy(config)`` is the `Policy` those parameters fly. `obtain` puts them
together with the run's directory: a trained policy is saved there as soon as training ends
(and loaded instead of retrained by a rerun), and training saves its progress there after each
chunk, so an interrupted run loses at most the chunk in flight.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from x8jax import PID, PIDGains
from x8jax.env import EnvParams


@dataclasses.dataclass(frozen=True)
class Setup:
    """What determines a controller's parameters: its config, training EnvParams, seeds."""

    config: Any  # a config dataclass (or PIDGains)
    train_params: EnvParams
    seeds: tuple  # the integers naming each model's PRNG key

    def describe(self) -> dict:
        """The config and seeds as JSON (saved beside the run)."""
        from x8jax.agents.checkpoint import config_to_dict
        return {"config": jsonable(config_to_dict(self.config)), "seeds": list(self.seeds)}

    def fingerprint(self) -> str:
        """12 hex digits of a hash of the config, the seeds and every training EnvParams value
        (static fields included), so a change of any of them is a new run."""
        digest = hashlib.sha256(json.dumps(self.describe(), sort_keys=True).encode())
        leaves, treedef = jax.tree.flatten(self.train_params)
        digest.update(str(treedef).encode())
        for leaf in leaves:
            digest.update(np.ascontiguousarray(np.asarray(leaf)).tobytes())
        return digest.hexdigest()[:12]


def jsonable(value):
    """Arrays and tuples inside a config dict as plain lists and numbers."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, (np.ndarray, jnp.ndarray, np.generic)):
        return np.asarray(value).tolist()
    return value


@dataclasses.dataclass(frozen=True)
class Controller:
    name: str
    variants: tuple
    trained: bool
    setup: Callable  # (variant, preset, train_params, n_seeds) -> Setup
    policy: Callable  # config -> Policy
    # (setup, variant, run_dir, progress) -> (params_batch, extras dict, curves dict of arrays)
    train: Callable | None = None
    budget: Callable = lambda setup: 0  # setup -> training env steps per seed


def obtain(controller: Controller, setup: Setup, variant: str, run_dir: str, progress):
    """``(policy, params_batch, extras)`` for a run: PID's gains; an agent's saved policy from
    ``run_dir`` if it was trained before, else trained now (resuming any saved progress) and
    saved, with its learning curves, before anything is evaluated."""
    policy = controller.policy(setup.config)
    if not controller.trained:
        return policy, jax.tree.map(lambda x: jnp.asarray(x)[None], setup.config), {}
    from x8jax.agents import checkpoint
    policy_dir = os.path.join(run_dir, "policy")
    if os.path.exists(os.path.join(policy_dir, "policy.json")):
        saved = checkpoint.load_policy(policy_dir)
        progress(f"  {controller.name}/{variant}: trained policy loaded from {policy_dir}")
        return policy, saved.params, saved.metadata
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "setup.json"), "w") as f:
        json.dump(setup.describe(), f, indent=1)
    params_batch, extras, curves = controller.train(setup, variant, run_dir, progress)
    np.savez(os.path.join(run_dir, "curves.npz"), **curves)
    extras = {**extras, "policy_path": policy_dir}
    checkpoint.save_policy(policy_dir, controller.name, setup.config, params_batch, extras)
    training = os.path.join(run_dir, "training.npz")
    if os.path.exists(training):
        os.remove(training)  # the saved policy supersedes the progress file
    progress(f"  {controller.name}/{variant}: policy saved to {policy_dir}")
    return policy, params_batch, extras


def pid_setup(variant, preset, train_params, n_seeds):
    """The paper's PID: nothing to train, one "seed"."""
    del variant, preset, n_seeds
    return Setup(PIDGains(), train_params, (0,))


# TD-MPC2: the sweep's preset names map to the agent's presets; TDMPC2_OVERRIDES (field ->
# value) changes the chosen preset, e.g. a shorter budget: {"total_steps": 40_000}. Model i
# trains from jax.random.split(PRNGKey(0), n)[i].
TDMPC2_PRESETS = {"tiny": "tiny", "quick": "quick", "paper": "paper"}
TDMPC2_OVERRIDES: dict = {}


def tdmpc2_setup(variant, preset, train_params, n_seeds):
    from x8jax.agents import tdmpc2
    if preset not in TDMPC2_PRESETS:
        raise ValueError(f"unknown preset {preset!r} for tdmpc2; choose one of "
                         f"{sorted(TDMPC2_PRESETS)}")
    config = tdmpc2.get_config(TDMPC2_PRESETS[preset], variant, **TDMPC2_OVERRIDES)
    return Setup(config, tdmpc2.train_params_for(variant, train_params), tuple(range(n_seeds)))


def tdmpc2_train(setup, variant, run_dir, progress):
    """TD-MPC2 trained on every seed vmapped; evaluated as the planner (no exploration).

    Extras: the budget, the training time and the policy prior flown alone on the no-wind easy
    and medium targets (its RMSE and actuation fluctuation: what CAPS acts on)."""
    import time
    from x8jax import evaluate_policy, make_params
    from x8jax.agents import tdmpc2

    config, n = setup.config, len(setup.seeds)
    progress(f"  tdmpc2/{variant}: {config.total_steps:,} steps x {n} seed(s)")
    start = time.time()
    state, history = tdmpc2.train_seeds(config, setup.train_params,
                                        jax.random.split(jax.random.PRNGKey(0), n),
                                        progress=progress,
                                        checkpoint=os.path.join(run_dir, "training.npz"))
    train_seconds = time.time() - start
    prior = [evaluate_policy(tdmpc2.prior_policy(config), state.params, make_params("nominal"),
                             refs) for refs in ("easy", "medium")]
    extras = {"train_steps": config.total_steps,
              "train_seconds": train_seconds,
              "prior_nominal_rmse": sum(m["rmse"] for m in prior) / 2,
              "prior_nominal_fluct": sum(m["fluct"] for m in prior) / 2}
    online = [h for h in history if h.get("return") is not None]
    curves = {"steps": np.array([h["steps"] for h in online]),
              "episode_return": np.array([[h["return"] for h in online]])}
    return state.params, extras, curves


# PPO and SAC: the sweep's preset names are the configs' presets. The paper's seed numbers
# name the first five models' PRNG keys (another framework's random streams cannot be matched).
MODEL_FREE_SEEDS = (1, 2164, 2989, 4508, 6930)


def model_free_seed(i: int) -> int:
    return MODEL_FREE_SEEDS[i] if i < len(MODEL_FREE_SEEDS) else 10_000 + i


def model_free_module(algo):
    from x8jax.agents import ppo, sac
    return {"ppo": ppo, "sac": sac}[algo]


def model_free_setup(algo, variant, preset, train_params, n_seeds):
    """caps sets lambda 0.05; avp trains on the AVP reward with the paper's clips for the
    agent."""
    from x8jax.scenarios import AVP_CLIPS, AVP_CLIPS_PPO
    module = model_free_module(algo)
    config_type = module.PPOConfig if algo == "ppo" else module.SACConfig
    config = config_type.preset(preset, **({"caps_lambda": 0.05} if variant == "caps" else {}))
    if variant == "avp":
        clips = AVP_CLIPS_PPO if algo == "ppo" else AVP_CLIPS
        train_params = train_params.replace(
            reward_clips=jnp.asarray(clips, train_params.reward_clips.dtype))
    return Setup(config, train_params, tuple(model_free_seed(i) for i in range(n_seeds)))


def model_free_budget(algo, setup) -> int:
    return model_free_module(algo).make_trainer(setup.config, setup.train_params).total_env_steps


def model_free_train(algo, setup, variant, run_dir, progress):
    """PPO or SAC trained on every seed in one program, saving progress after each chunk;
    extras record budget, time and throughput."""
    from x8jax.agents.common import run_training
    trainer = model_free_module(algo).make_trainer(setup.config, setup.train_params)
    progress(f"  {algo}/{variant}: {trainer.total_env_steps:,} env steps x {len(setup.seeds)} "
             f"seed(s) in one program")
    result, timing = run_training(trainer, jnp.stack([jax.random.PRNGKey(s) for s in setup.seeds]),
                                  progress=progress, label=f"  {algo}/{variant}",
                                  checkpoint=os.path.join(run_dir, "training.npz"))
    metrics = jax.device_get(result["metrics"])
    returns = np.asarray(metrics["episode_return"])[:, -5:]
    extras = {"train_seeds": list(setup.seeds),
              "train_env_steps": timing["env_steps_per_model"],
              "train_seconds": timing["train_seconds"],
              "train_env_steps_per_s": timing["env_steps_per_s"],
              "train_resumed_from_iteration": timing["resumed_from"],
              "train_reward_clips": np.asarray(setup.train_params.reward_clips).tolist(),
              "untrained_periodic_eval_rmse": float(np.mean(result["eval_untrained"]["eval_rmse"])),
              "final_train_return": (float(np.nanmean(returns))
                                     if np.isfinite(returns).any() else None)}
    curves = {"steps": trainer.env_steps_init
              + trainer.env_steps_per_iteration * np.arange(1, trainer.num_iterations + 1),
              "eval_rmse": np.asarray(metrics["eval_rmse"]),
              "episode_return": np.asarray(metrics["episode_return"])}
    progress(f"  {algo}/{variant}: trained in {timing['train_seconds']:.0f} s "
             f"({timing['env_steps_per_s']:,.0f} env-steps/s)")
    return result["policy_params"], extras, curves


def agent_policy(name, config):
    from x8jax.agents.checkpoint import policy_for
    return policy_for(name, config)


CONTROLLERS = {
    "pid": Controller("pid", ("base",), trained=False, setup=pid_setup,
                      policy=lambda config: PID),
    **{algo: Controller(algo, ("base", "caps", "avp"), trained=True,
                        setup=functools.partial(model_free_setup, algo),
                        policy=functools.partial(agent_policy, algo),
                        train=functools.partial(model_free_train, algo),
                        budget=functools.partial(model_free_budget, algo))
       for algo in ("ppo", "sac")},
    "tdmpc2": Controller("tdmpc2", ("base", "avp", "caps"), trained=True, setup=tdmpc2_setup,
                         policy=functools.partial(agent_policy, "tdmpc2"), train=tdmpc2_train,
                         budget=lambda setup: setup.config.total_steps),
}


def get_controller(name: str) -> Controller:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown algorithm {name!r}; choose from {sorted(CONTROLLERS)}")
    return CONTROLLERS[name]
