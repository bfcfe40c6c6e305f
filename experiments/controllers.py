"""How the experiments obtain a controller of `x8jax.agents.registry` (designed: given;
learned: trained).

``make_setup(entry, variant, preset, train_params, n_seeds)`` fixes everything that determines the
result (config, training EnvParams, seeds) as a `Setup`, whose `fingerprint` keys the stored
records. `obtain` gives the policy and its parameter batch for a run directory: a designed
controller's parameters (built from its config on the training EnvParams); an agent's saved
policy, or else the agent trained there on every seed in one program (`train_agent`, the same
path for every algorithm), saving its progress after each chunk so an interrupted run resumes,
and its policy as soon as training ends.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from x8jax import make_params
from x8jax.agents import registry
from x8jax.agents.presets import seeds_for
from x8jax.task.env import EnvParams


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


def make_setup(entry, variant: str, preset: str | None, train_params: EnvParams,
               n_seeds: int, overrides: dict | None = None) -> Setup:
    """The `Setup` of a registry entry's run; ``overrides``: config fields set over the
    preset's and the variant's (``--set``). A designed controller has one "seed"."""
    return Setup(entry.config(preset, variant, **(overrides or {})),
                 entry.train_params(variant, train_params), entry.seeds(n_seeds))


def run_setup(run, preset: str, seeds: int | None = None, overrides: dict | None = None):
    """``(entry, n_seeds, setup)`` of one sweep run (an `experiments.sweeps.Run`): its registry
    entry, the seeds it trains together (``seeds`` None: the preset's) and its `Setup`, whose
    `fingerprint` is the config id that its records carry and that ``--dry-run`` prints."""
    entry = registry.get(run.controller)
    n_seeds = seeds_for(preset, entry, seeds)
    setup = make_setup(entry, run.variant, preset, make_params(run.train_scenario), n_seeds,
                       (overrides or {}).get(run.controller, {}))
    return entry, n_seeds, setup


def budget(entry, setup: Setup) -> int:
    """Training env steps per model (0 for a designed controller)."""
    return entry.make_trainer(setup.config, setup.train_params).total_env_steps if (
        entry.trained) else 0


def obtain(controller, setup: Setup, variant: str, run_dir: str, progress,
           log_metrics=None):
    """``(policy, params_batch, extras)`` for a run: a designed controller's parameters; an
    agent's saved policy from ``run_dir`` if it was trained before, else trained now (resuming
    any saved progress) and saved, with its learning curves, before anything is evaluated.
    In a `jax.distributed` group every process trains its block and only process 0 writes."""
    policy = controller.policy(setup.config)
    if not controller.trained:
        params = controller.params(setup.config, setup.train_params)
        return policy, jax.tree.map(lambda x: jnp.asarray(x)[None], params), {}
    from x8jax.agents import checkpoint, sharding
    policy_dir = os.path.join(run_dir, "policy")
    sharding.meet("obtain a policy")  # every process decides alike whether to train
    if os.path.exists(os.path.join(policy_dir, "policy.json")):
        saved = checkpoint.load_policy(policy_dir)
        progress(f"  {controller.name}/{variant}: trained policy loaded from {policy_dir}")
        # Where it lies now: a run directory copied from another folder keeps its metadata.
        return policy, saved.params, {**saved.metadata, "policy_path": policy_dir}
    os.makedirs(run_dir, exist_ok=True)
    writer = sharding.is_writer()
    if writer:
        with open(os.path.join(run_dir, "setup.json"), "w") as f:
            json.dump(setup.describe(), f, indent=1)
    params_batch, extras, curves = train_agent(controller, setup, variant, run_dir, progress,
                                               log_metrics)
    extras = {**extras, "policy_path": policy_dir}
    if writer:
        np.savez(os.path.join(run_dir, "curves.npz"), **curves)
        checkpoint.save_policy(policy_dir, controller.name, setup.config, params_batch, extras)
        progress(f"  {controller.name}/{variant}: policy saved to {policy_dir}")
    training = os.path.join(run_dir, progress_file_name())
    if os.path.exists(training):
        os.remove(training)  # the saved policy supersedes this process's progress file
    return policy, params_batch, extras


def progress_file_name() -> str:
    """This process's training progress file in a run directory."""
    processes = jax.process_count()
    return ("training.npz" if processes == 1
            else f"training-process{jax.process_index()}-of-{processes}.npz")


def train_agent(controller, setup: Setup, variant: str, run_dir: str, progress,
                log_metrics=None):
    """Every seed of ``setup`` trained in one program, saving progress after each chunk;
    ``log_metrics`` (`experiments.metric_logs.MetricLog.for_run`) gets the progress lines'
    metrics.

    Returns the parameter batch (leading seed axis), extras for the records (budget, time,
    throughput, devices, the algorithm's own `evaluation_extras`) and the learning curves:
    every training metric per seed and iteration.
    The seeds are split over the local devices (`x8jax.agents.sharding`); in a
    `jax.distributed` group each process trains its block of them, saving its own progress,
    and every process receives all of them at the end."""
    from x8jax.agents import sharding
    from x8jax.agents.host_loop import run_training
    trainer = controller.make_trainer(setup.config, setup.train_params)
    n, processes = len(setup.seeds), sharding.process_count()
    label = f"  {controller.name}/{variant}"
    if processes > 1:
        label += f" [process {jax.process_index()}/{processes}]"
    block = sharding.process_block(n)
    devices = sharding.describe(models=block.stop - block.start)  # what run_training gets
    progress(f"{label}: {trainer.total_env_steps:,} env steps x {n} seed(s) in one program, on "
             f"{devices}")
    keys = jnp.stack([jax.random.PRNGKey(s) for s in setup.seeds])
    result, timing = run_training(trainer, sharding.block_of(keys, n), progress=progress,
                                  label=label,
                                  checkpoint=os.path.join(run_dir, progress_file_name()),
                                  log_metrics=log_metrics)
    group_rate = timing["env_steps_per_s"] * n / (block.stop - block.start)  # padding excluded
    result = sharding.gather_blocks(result, n)
    metrics = result["metrics"]
    returns = np.asarray(metrics["episode_return"])[:, -5:]
    untrained = result["eval_untrained"].get("eval_rmse")
    extras = {"train_seeds": list(setup.seeds),
              "train_env_steps": timing["env_steps_per_model"],
              "train_seconds": timing["train_seconds"],
              "train_env_steps_per_s": group_rate,
              "train_devices": devices,
              "train_resumed_from_iteration": timing["resumed_from"],
              "train_reward_clips": np.asarray(setup.train_params.reward_clips).tolist(),
              "untrained_periodic_eval_rmse": (None if untrained is None
                                               else float(np.mean(untrained))),
              "final_train_return": (float(np.nanmean(returns))
                                     if np.isfinite(returns).any() else None)}
    if controller.evaluation_extras is not None:
        extras.update(controller.evaluation_extras(setup.config, result["policy_params"]))
    steps = np.array([trainer.env_steps_after(i) for i in range(1, trainer.num_iterations + 1)])
    # Every metric per seed and iteration (NaN where a phase has none): the figures draw the
    # return and the periodic RMSE; the rest (losses, TD-MPC2's prior saturation) are kept
    # for diagnosis after the run.
    curves = {"steps": steps, **{name: np.asarray(values) for name, values in metrics.items()}}
    progress(f"{label}: trained in {timing['train_seconds']:.0f} s "
             f"({timing['env_steps_per_s']:,.0f} env-steps/s)")
    return result["policy_params"], extras, curves
