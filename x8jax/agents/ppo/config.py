"""PPO settings: `PPOHyper` (values that may differ per model in one program, vmappable) and
`PPOConfig` (static sizes and switches, with the presets paper, fast, quick and tiny)."""

from __future__ import annotations

import dataclasses

from flax import struct

from x8jax.agents.config import PresetConfig, check_positive
from x8jax.agents.memory import MEMORIES

TRUNCATION_BOOTSTRAPS = ("final_obs", "next_episode")  # see `losses.advantages_and_returns`


@struct.dataclass
class PPOHyper:
    """Hyperparameters that may differ between models trained in one program (vmappable)."""

    learning_rate: float = 3e-4  # Adam, linearly annealed to 0 over the updates
    caps_lambda: float = 0.0  # CAPS temporal weight; the paper's CAPS variant uses 0.05
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    clip_coef: float = 0.2  # policy ratio and value clipping
    max_grad_norm: float = 0.5
    gamma: float = 0.99  # also the reward normaliser's discount
    gae_lambda: float = 0.95


@dataclasses.dataclass(frozen=True)
class PPOConfig(PresetConfig):
    """Sizes and switches (static). Defaults are the paper's; see `PRESETS`."""

    num_envs: int = 6
    num_steps: int = 2048  # per environment per update
    total_timesteps: int = 750_000  # updates = total // (num_envs * num_steps)
    num_minibatches: int = 32
    update_epochs: int = 10
    hidden: tuple = (64, 64)
    anneal_lr: bool = True
    normalize_reward: bool = True
    return_reset_on_truncation: bool = False  # see x8jax.agents.normalization
    # What a truncated (time-limit) episode's GAE bootstraps from: "final_obs", its own last
    # observation (and the trace stops); "next_episode", the paper's code: the next episode's
    # first observation, the trace running on (the package docstring).
    truncation_bootstrap: str = "final_obs"
    eval_every: int = 10  # updates between periodic evaluations (and after the last)
    eval_targets: int = 4  # per reference set (easy, medium)
    eval_steps: int = 1000
    # Ours (x8jax.agents.ppo.memory): "none" is the paper's MLP; "history" or "gru".
    memory: str = "none"
    history_length: int = 8  # observations stacked by memory="history" (80 ms at 100 Hz)
    gru_size: int = 64  # GRU hidden state
    # GRU training sequences (divides num_steps): 32 steps (0.32 s) of backpropagation through
    # time; the state carries on from the rollout beyond them. The GRU's steps are sequential,
    # so the update's time grows with the length (docs/robustness.md).
    sequence_length: int = 32
    hyper: PPOHyper = PPOHyper()

    PRESETS = {
        "paper": {},
        # The sweeps' `fast` preset: PPO's paper settings already train 5 seeds in minutes.
        "fast": {},
        # About a fifth of the paper's budget: a few minutes for 2 seeds on a 2-core CPU.
        "quick": {"num_steps": 1024, "total_timesteps": 153_600, "eval_every": 5,
                  "eval_steps": 500},
        # Seconds: smoke runs of the whole pipeline (tests); the policy barely moves.
        "tiny": {"num_envs": 2, "num_steps": 128, "total_timesteps": 2 * 128 * 8,
                 "num_minibatches": 2, "update_epochs": 2, "eval_every": 4, "eval_targets": 1,
                 "eval_steps": 200},
    }

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.batch_size

    def validate(self) -> None:
        check_positive(self, "num_envs", "num_steps", "total_timesteps", "num_minibatches",
                       "update_epochs", "eval_every", "eval_targets", "eval_steps")
        if self.batch_size % self.num_minibatches:
            raise ValueError(f"num_envs * num_steps = {self.batch_size} must be divisible by "
                             f"num_minibatches = {self.num_minibatches}")
        if self.num_updates < 1:
            raise ValueError(f"total_timesteps = {self.total_timesteps} is below one update of "
                             f"num_envs * num_steps = {self.batch_size} steps")
        if self.memory not in MEMORIES:
            raise ValueError(f"unknown memory {self.memory!r}; choose one of {MEMORIES}")
        if self.truncation_bootstrap not in TRUNCATION_BOOTSTRAPS:
            raise ValueError(f"unknown truncation_bootstrap {self.truncation_bootstrap!r}; "
                             f"choose one of {TRUNCATION_BOOTSTRAPS}")
        check_positive(self, "history_length", "gru_size", "sequence_length")
        if self.memory == "gru":
            sequences, rest = divmod(self.num_steps, self.sequence_length)
            if rest or (sequences * self.num_envs) % self.num_minibatches:
                raise ValueError(
                    f"memory='gru' trains on sequences: num_steps = {self.num_steps} must be a "
                    f"multiple of sequence_length = {self.sequence_length}, and the "
                    f"num_envs * num_steps / sequence_length sequences a multiple of "
                    f"num_minibatches = {self.num_minibatches}")
