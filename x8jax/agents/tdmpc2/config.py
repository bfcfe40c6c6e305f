"""TD-MPC2 settings: one frozen, hashable dataclass; presets paper, small, quick and tiny.

Every field is static (sizes, counts and coefficients are compiled into the program), so a config
can key caches (the evaluation's compiled rollout is reused per config); TD-MPC2 has no vmappable
hyperparameters. ``TDMPC2Config.preset(name, **overrides)`` as PPO's and SAC's configs
(`x8jax.agents.common.PresetConfig`). The variants (base, AVP's reward, CAPS's ``caps_coef``
on the policy prior) are TD-MPC2's registry entry (`x8jax.agents.tdmpc2`).
"""

from __future__ import annotations

import dataclasses

from x8jax.agents.common import PresetConfig, check_positive


@dataclasses.dataclass(frozen=True)
class TDMPC2Config(PresetConfig):
    """Sizes, schedule and coefficients. Defaults are the paper's; see `PRESETS`.

    Training runs in iterations of ``steps_per_iteration`` steps (or updates):
    `seed_iterations` of random steps, as many of the burst of updates, then online steps."""

    # Model sizes (the 5M preset of Hansen et al. by default).
    latent_dim: int = 512
    enc_dim: int = 256
    mlp_dim: int = 512
    num_q: int = 5
    num_bins: int = 101
    vmin: float = -10.0  # two-hot support, in symlog space
    vmax: float = 10.0
    simnorm_dim: int = 8
    q_dropout: float = 0.01
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    # MPPI planner.
    horizon: int = 3
    iterations: int = 6
    num_samples: int = 512
    num_elites: int = 64
    num_pi_trajs: int = 24
    temperature: float = 0.5
    min_std: float = 0.05
    max_std: float = 2.0
    # Schedule and replay.
    total_steps: int = 750_000
    seed_steps: int = 10_000
    steps_per_iteration: int = 1000  # divides seed_steps and total_steps
    buffer_size: int = 1_000_000
    batch_size: int = 256
    # Losses and optimisers.
    discount: float = 0.99
    rho: float = 0.5
    tau: float = 0.01  # Polyak rate of the target Q heads and of the running scale
    lr: float = 3e-4
    enc_lr_scale: float = 0.3
    grad_clip_norm: float = 20.0
    consistency_coef: float = 20.0
    reward_coef: float = 0.1
    value_coef: float = 0.1
    entropy_coef: float = 1e-4
    caps_coef: float = 0.0  # > 0: CAPS temporal term on the policy prior's mean action

    PRESETS = {
        # The paper's Table 5 with the 5M model: the defaults above.
        "paper": {},
        # 100k steps x 2 seeds vmapped in about 40 minutes on a shared 2-core CPU
        # (docs/tdmpc2.md).
        "small": {"latent_dim": 64, "enc_dim": 64, "mlp_dim": 64, "num_q": 2, "num_samples": 128,
                  "num_elites": 16, "num_pi_trajs": 8, "iterations": 3, "total_steps": 100_000,
                  "seed_steps": 5_000, "buffer_size": 100_000, "batch_size": 64},
        # The experiments' quick sweep, sized by cost: the planner flies every step of up to 8
        # evaluation sets. 10k steps are too few to learn this task (docs/tdmpc2.md): pipeline
        # figures only.
        "quick": {"latent_dim": 32, "enc_dim": 32, "mlp_dim": 32, "num_q": 2, "num_bins": 21,
                  "num_samples": 32, "num_elites": 4, "num_pi_trajs": 2, "iterations": 2,
                  "total_steps": 10_000, "seed_steps": 1_000, "steps_per_iteration": 500,
                  "buffer_size": 10_000, "batch_size": 64},
        # Unit tests: seconds to compile and run; iterations of 5 steps fit the tests' budgets
        # (500 seed steps, 505 in all).
        "tiny": {"latent_dim": 16, "enc_dim": 32, "mlp_dim": 32, "num_q": 2, "num_bins": 21,
                 "num_samples": 32, "num_elites": 8, "num_pi_trajs": 4, "iterations": 2,
                 "total_steps": 2_000, "seed_steps": 500, "steps_per_iteration": 5,
                 "buffer_size": 2_000, "batch_size": 32},
    }

    @property
    def seed_iterations(self) -> int:
        """Iterations of random steps, and as many of the burst of updates after them."""
        return self.seed_steps // self.steps_per_iteration

    @property
    def num_iterations(self) -> int:
        return 2 * self.seed_iterations + (self.total_steps - self.seed_steps) // (
            self.steps_per_iteration)

    def env_steps_after(self, iterations: int) -> int:
        """Environment steps per seed after ``iterations`` iterations (the burst steps none)."""
        stepping = min(iterations, self.seed_iterations) + max(
            0, iterations - 2 * self.seed_iterations)
        return stepping * self.steps_per_iteration

    def validate(self) -> None:
        check_positive(self, "horizon", "iterations", "num_samples", "batch_size",
                       "steps_per_iteration")
        if self.latent_dim % self.simnorm_dim:
            raise ValueError(f"latent_dim {self.latent_dim} must be a multiple of simnorm_dim "
                             f"{self.simnorm_dim}")
        if not 0 <= self.num_pi_trajs < self.num_samples:
            raise ValueError(f"num_pi_trajs {self.num_pi_trajs} must lie in [0, num_samples "
                             f"{self.num_samples})")
        if not 1 <= self.num_elites <= self.num_samples:
            raise ValueError(f"num_elites {self.num_elites} must lie in [1, num_samples "
                             f"{self.num_samples}]")
        if self.num_q < 2:
            raise ValueError(f"num_q must be at least 2 (two heads are drawn), got {self.num_q}")
        if not self.horizon <= self.seed_steps <= self.total_steps:
            raise ValueError(f"seed_steps {self.seed_steps} must lie in [horizon {self.horizon}, "
                             f"total_steps {self.total_steps}]")
        if self.seed_steps % self.steps_per_iteration or (
                self.total_steps % self.steps_per_iteration):
            raise ValueError(f"steps_per_iteration = {self.steps_per_iteration} must divide "
                             f"seed_steps = {self.seed_steps} and total_steps = "
                             f"{self.total_steps}")
        if self.buffer_size < self.horizon + 1:
            raise ValueError(f"buffer_size {self.buffer_size} must exceed horizon {self.horizon}")
