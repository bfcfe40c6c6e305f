"""How much memory a training run needs, estimated from its config before anything compiles, and
how much the device has: a run that cannot fit is refused instead of failing (or swapping) an
hour in.

`model_footprint` counts, per model:

* the trainer's state, leaf by leaf, from ``jax.eval_shape`` of its ``init`` (traced, not
  compiled): the networks' parameters (target copies included), the optimisers' state, the
  replay buffer, and the rest (environment states, reward normaliser, keys, metric rows);
* one iteration's batch, from the config (`BATCH_VALUES`): the rollout or sampled batch the
  update holds at once and the networks' activations on it (each layer's output and its
  gradient), or TD-MPC2's planner's samples.

It leaves out XLA's own temporaries (such as a copy of a replay buffer updated in a loop), the
compiled programs and the evaluation's rollouts: it aims at the order of magnitude, not the
byte. Against XLA's memory analysis of the compiled training loop on the CPU (arguments plus
temporaries) it gave 0.8x (PPO tiny, 1000 models), 1.0x (SAC fast), 0.5x (TD-MPC2 fast, whose
loop copies its buffer) and 1.3x (APG tiny); a whole training of PPO tiny with 3000 models on
two CPU devices, checkpoints included, grew the process by 2.4 GiB against 1.5 GiB estimated
(the rest: compiling and XLA's temporaries).
`run_bytes` scales it to a run: every model's state, every model's batch at once (with
``--block-size``, one block per device at a time), and on the CPU a second copy of the state,
the host copy each checkpoint is written from.
"""

from __future__ import annotations

import dataclasses
import math
import os

import jax
import jax.numpy as jnp

from x8jax.agents.trainer import empty_metrics
from x8jax.task.env import ACTION_SIZE, OBS_SIZE

GIB = 2 ** 30


@dataclasses.dataclass(frozen=True)
class Footprint:
    """Bytes one model holds: its state by kind, and one iteration's batch."""

    parameters: int
    optimiser: int
    replay: int
    other: int
    batch: int

    @property
    def state(self) -> int:
        return self.parameters + self.optimiser + self.replay + self.other

    def describe(self) -> str:
        parts = ", ".join(f"{name} {format_bytes(getattr(self, name))}"
                          for name in ("parameters", "optimiser", "replay", "other", "batch"))
        return f"{format_bytes(self.state + self.batch)} per model ({parts})"


def format_bytes(count: float) -> str:
    for unit, size in (("GiB", GIB), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if count >= size:
            return f"{count / size:.1f} {unit}"
    return f"{int(count)} B"


def leaf_kind(path: str) -> str:
    """Which part of a footprint a state leaf (its `jax.tree_util.keystr`) belongs to."""
    first = path.split(".")[1].split("[")[0] if path.startswith(".") else path
    if "opt" in first:
        return "optimiser"
    if first == "buffer":
        return "replay"
    if "params" in first or "target" in first:
        return "parameters"
    return "other"


def ppo_batch_values(config) -> int:
    """The rollout (observation as the networks see it, action, log-prob, value, reward, done,
    bootstrap value, advantage and return per step) and both networks' activations on one
    minibatch."""
    width = {"none": OBS_SIZE, "history": OBS_SIZE * config.history_length,
             "gru": OBS_SIZE + 2 * config.gru_size}[config.memory]
    rows = config.num_envs * config.num_steps
    return rows * (width + ACTION_SIZE + 7) + rows // config.num_minibatches * 4 * sum(
        config.hidden)


def sac_batch_values(config) -> int:
    """The iteration's pending transitions and one sampled batch through the actor, the twin
    Qs and their targets (5 networks' activations and gradients)."""
    transition = 2 * OBS_SIZE + ACTION_SIZE + 3
    return (config.num_envs * config.steps_per_iteration * transition
            + config.batch_size * (transition + 10 * sum(config.hidden)))


def tdmpc2_batch_values(config) -> int:
    """A batch of horizon + 1 step windows through the encoder, dynamics, reward, policy and Q
    heads (activations and gradients), and one planner iteration's sampled trajectories."""
    layers = config.enc_dim + config.latent_dim + config.mlp_dim * (3 + config.num_q)
    window = config.batch_size * (config.horizon + 1)
    plans = config.num_envs * config.num_samples * config.horizon
    return (window * (OBS_SIZE + ACTION_SIZE + 3 + 2 * layers + config.num_q * config.num_bins)
            + plans * (config.latent_dim + ACTION_SIZE + config.mlp_dim * (2 + config.num_q)))


def apg_batch_values(config) -> int:
    """The differentiated window: per environment and step the observation, action and both
    networks' activations and gradients (the simulator's own intermediates are not counted)."""
    layers = sum(config.hidden) + sum(config.critic_hidden)
    return config.num_envs * config.horizon * (OBS_SIZE + ACTION_SIZE + 4 * layers)


BATCH_VALUES = {"ppo": ppo_batch_values, "sac": sac_batch_values,
                "tdmpc2": tdmpc2_batch_values, "apg": apg_batch_values}


def model_footprint(algorithm: str, trainer, config) -> Footprint:
    """One model's `Footprint` under ``trainer`` (built from ``config``); an algorithm without
    a `BATCH_VALUES` entry counts its state only."""
    state, _ = jax.eval_shape(trainer.init, jax.random.PRNGKey(0), trainer.default_hyper)
    sizes = dict.fromkeys(("parameters", "optimiser", "replay", "other"), 0)
    for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]:
        sizes[leaf_kind(jax.tree_util.keystr(path))] += leaf.size * leaf.dtype.itemsize
    metrics = jax.eval_shape(lambda s: empty_metrics(trainer, s), state)
    sizes["other"] += sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(metrics))
    values = BATCH_VALUES[algorithm](config) if algorithm in BATCH_VALUES else 0
    return Footprint(**sizes, batch=values * jnp.zeros(()).dtype.itemsize)


def run_bytes(footprint: Footprint, models: int, devices: int, block_size: int | None,
              platform: str) -> int:
    """Bytes one device holds for ``models`` models split over ``devices`` (each holding its
    share of the states; with ``block_size``, one block's batch at a time); on the CPU, where
    the devices share the host's memory, the whole run, checkpoint copy included."""
    per_device = math.ceil(models / devices)
    working = per_device if block_size is None else min(block_size, per_device)
    if platform == "cpu":
        return models * 2 * footprint.state + devices * working * footprint.batch
    return per_device * footprint.state + working * footprint.batch


def available_bytes(device) -> tuple:
    """``(bytes, where from)`` one ``device`` can hold: an accelerator's ``bytes_limit``
    (`memory_stats`); on the CPU the host's MemAvailable (/proc/meminfo), else its physical
    memory (`os.sysconf`)."""
    stats = device.memory_stats() if device.platform != "cpu" else None
    if stats and "bytes_limit" in stats:
        return stats["bytes_limit"], f"{device.platform} bytes_limit"
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "MemAvailable"
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"), "physical memory"
