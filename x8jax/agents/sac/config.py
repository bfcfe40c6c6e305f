"""SAC's settings: `SACHyper` (vmappable hyperparameters) and `SACConfig` (static sizes and
switches) with the presets paper, fast, quick and tiny.

Defaults are the paper's. The opt-in settings of ours (off in ``paper``; the ``fast`` preset uses
them, docs/sac.md): ``num_envs`` environments per vector step, ``updates_per_step`` updates
after each, LayerNorm critics (``critic_layer_norm``), n-step targets (``n_step``,
`x8jax.agents.sac.train.n_step_transition`), the observation centred and scaled
(``obs_scaling``, `x8jax.task.obs_transforms.scale_obs`: the agent, its buffer and its
evaluation policy see only scaled observations) and half of each batch mirrored left-right
(``mirror_augment``, `x8jax.agents.sac.train.mirror_half`).
"""

from __future__ import annotations

import dataclasses

from flax import struct

from x8jax.agents.config import PresetConfig, check_positive


@struct.dataclass
class SACHyper:
    """Hyperparameters that may differ between models trained in one program (vmappable)."""

    policy_lr: float = 3e-4
    q_lr: float = 1e-3
    alpha_lr: float = 1e-3  # CleanRL uses the Q learning rate for the temperature
    caps_lambda: float = 0.0  # CAPS temporal weight; the paper's CAPS variant uses 0.05
    gamma: float = 0.99  # also the reward normaliser's discount
    tau: float = 0.005
    target_entropy: float = -2.0  # -action_size
    initial_alpha: float = 1.0  # CleanRL's autotune starts from log alpha = 0


@dataclasses.dataclass(frozen=True)
class SACConfig(PresetConfig):
    """Sizes and switches (static). Defaults are the paper's; see `PRESETS`."""

    num_envs: int = 1
    total_timesteps: int = 750_000  # per model, random steps included
    learning_starts: int = 5_000  # uniformly random steps before any update
    buffer_size: int = 1_000_000
    batch_size: int = 256
    policy_frequency: int = 2
    hidden: tuple = (256, 256)
    autotune: bool = True  # False: alpha stays at initial_alpha
    normalize_reward: bool = True
    return_reset_on_truncation: bool = False  # see x8jax.agents.normalization
    steps_per_iteration: int = 1000  # environment steps (per env) per iteration
    # Ours, not the paper's (off by default): the settings of massively parallel off-policy
    # training (many environments per update, see `PRESETS["fast"]` and docs/sac.md).
    updates_per_step: int = 1  # gradient updates (Q, and the delayed policy) per vector step
    critic_layer_norm: bool = False  # LayerNorm in the twin Qs' hidden layers
    n_step: int = 1  # n-step TD targets (1: the paper's one-step target)
    obs_scaling: bool = False  # the airspeed centred and scaled (x8jax.task.obs_transforms.scale_obs)
    mirror_augment: bool = False  # half of each batch mirrored left-right (`mirror_half`)
    eval_every: int = 50  # iterations between periodic evaluations (and after the last)
    eval_targets: int = 4  # per reference set (easy, medium)
    eval_steps: int = 1000
    hyper: SACHyper = SACHyper()

    PRESETS = {
        "paper": {},
        # Ours (docs/sac.md, row L): the paper's 750k steps per seed from 2 environments stepped
        # together, 2 updates per vector step (the paper's one update per env step) of 32-32
        # networks on batches of 64, LayerNorm critics, 20-step targets (0.2 s at 100 Hz) and
        # half of each batch mirrored left-right. The quickest setting measured on a 2-core CPU
        # at the paper's SAC quality (5 seeds on two CPU devices: nominal 0.0481 +- 0.0019, the
        # paper's 0.0664; hard 0.1096 +- 0.0098 against 0.1115; 3-step targets gave 0.143).
        # The buffer holds the whole budget (749,120 steps), as the paper's 1M does, so it never
        # wraps and trains the same bits; a quarter less to hold and to save. The AVP variant
        # learns with 5-step targets under fast (its registry variant, docs/sac.md "AVP").
        "fast": {"num_envs": 2, "updates_per_step": 2, "hidden": (32, 32), "batch_size": 64,
                 "critic_layer_norm": True, "n_step": 20, "mirror_augment": True,
                 "learning_starts": 5120, "steps_per_iteration": 500, "buffer_size": 750_000},
        # Minutes on a 2-core CPU: the paper's schedule (one update per step) on a small
        # budget with smaller networks and batches.
        "quick": {"total_timesteps": 40_000, "learning_starts": 2_000, "buffer_size": 40_000,
                  "hidden": (64, 64), "batch_size": 128, "steps_per_iteration": 1000,
                  "eval_every": 10, "eval_steps": 500},
        # Seconds: smoke runs of the whole pipeline (tests); the policy barely moves.
        "tiny": {"total_timesteps": 1_200, "learning_starts": 200, "buffer_size": 1_200,
                 "hidden": (32, 32), "batch_size": 32, "steps_per_iteration": 100,
                 "eval_every": 5, "eval_targets": 1, "eval_steps": 200},
    }

    @property
    def random_steps(self) -> int:
        """Vector steps of uniformly random actions."""
        return self.learning_starts // self.num_envs

    @property
    def num_iterations(self) -> int:
        return (self.total_timesteps - self.learning_starts) // (
            self.num_envs * self.steps_per_iteration)

    def validate(self) -> None:
        check_positive(self, "num_envs", "total_timesteps", "learning_starts", "buffer_size",
                       "batch_size", "policy_frequency", "steps_per_iteration", "eval_every",
                       "eval_targets", "eval_steps", "updates_per_step", "n_step")
        if (self.steps_per_iteration * self.updates_per_step) % self.policy_frequency:
            raise ValueError(f"steps_per_iteration x updates_per_step = "
                             f"{self.steps_per_iteration} x {self.updates_per_step} must be a "
                             f"multiple of policy_frequency = {self.policy_frequency}")
        if self.mirror_augment and self.batch_size % 2:
            raise ValueError(f"mirror_augment mirrors half of each batch: batch_size = "
                             f"{self.batch_size} must be even")
        if self.random_steps < 1:
            raise ValueError(f"learning_starts = {self.learning_starts} gives no random step "
                             f"with num_envs = {self.num_envs}")
        if self.random_steps < self.n_step:
            raise ValueError(f"learning_starts = {self.learning_starts} gives fewer random "
                             f"vector steps than n_step = {self.n_step} with num_envs = "
                             f"{self.num_envs}")
        if self.num_iterations < 1:
            raise ValueError(f"total_timesteps = {self.total_timesteps} leaves no iteration of "
                             f"{self.num_envs} x {self.steps_per_iteration} steps after "
                             f"learning_starts = {self.learning_starts}")
