"""TD-MPC2 settings: one frozen, hashable dataclass; presets paper, small, quick and tiny.

Every field is static (sizes, counts and coefficients are compiled into the program), so a config
can key caches (the evaluation's compiled rollout is reused per config). Variants are applied on
top of a preset by `get_config`: ``base``, ``avp`` (a reward change: see `train_params_for`) and
``caps`` (a temporal smoothness term on the policy prior).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from x8jax.scenarios import AVP_CLIPS

VARIANTS = ("base", "avp", "caps")
CAPS_COEF = 0.05  # lambda_TS of Mysore et al. (2021), temporal term only


@dataclasses.dataclass(frozen=True)
class TDMPC2Config:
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

    def __post_init__(self):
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
        if self.horizon < 1 or self.iterations < 1:
            raise ValueError(f"horizon {self.horizon} and iterations {self.iterations} must be "
                             f">= 1")
        if not self.horizon <= self.seed_steps <= self.total_steps:
            raise ValueError(f"seed_steps {self.seed_steps} must lie in [horizon {self.horizon}, "
                             f"total_steps {self.total_steps}]")
        if self.buffer_size < self.horizon + 1:
            raise ValueError(f"buffer_size {self.buffer_size} must exceed horizon {self.horizon}")

    def replace(self, **changes) -> "TDMPC2Config":
        return dataclasses.replace(self, **changes)


PRESETS = {
    # The paper's Table 5 with the 5M model: the defaults above.
    "paper": TDMPC2Config(),
    # 100k steps x 2 seeds vmapped in about 40 minutes on a shared 2-core CPU (docs/tdmpc2.md).
    "small": TDMPC2Config(latent_dim=64, enc_dim=64, mlp_dim=64, num_q=2, num_samples=128,
                          num_elites=16, num_pi_trajs=8, iterations=3, total_steps=100_000,
                          seed_steps=5_000, buffer_size=100_000, batch_size=64),
    # The experiments' quick sweep, sized by cost: the planner flies every step of up to 8
    # evaluation sets. 10k steps are too few to learn this task (docs/tdmpc2.md): pipeline
    # figures only.
    "quick": TDMPC2Config(latent_dim=32, enc_dim=32, mlp_dim=32, num_q=2, num_bins=21,
                          num_samples=32, num_elites=4, num_pi_trajs=2, iterations=2,
                          total_steps=10_000, seed_steps=1_000, buffer_size=10_000,
                          batch_size=64),
    # Unit tests: seconds to compile and run.
    "tiny": TDMPC2Config(latent_dim=16, enc_dim=32, mlp_dim=32, num_q=2, num_bins=21,
                         num_samples=32, num_elites=8, num_pi_trajs=4, iterations=2,
                         total_steps=2_000, seed_steps=500, buffer_size=2_000, batch_size=32),
}


def get_config(preset: str = "small", variant: str = "base", **overrides) -> TDMPC2Config:
    """A preset with a variant applied and any field overridden by keyword."""
    if preset not in PRESETS:
        raise ValueError(f"unknown TD-MPC2 preset {preset!r}; choose one of {sorted(PRESETS)}")
    if variant not in VARIANTS:
        raise ValueError(f"unknown TD-MPC2 variant {variant!r}; choose one of {VARIANTS}")
    fields = {f.name for f in dataclasses.fields(TDMPC2Config)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown TD-MPC2 settings {unknown}; fields are {sorted(fields)}")
    config = PRESETS[preset]
    if variant == "caps":
        config = config.replace(caps_coef=CAPS_COEF)
    return config.replace(**overrides)


def train_params_for(variant: str, train_params):
    """The training EnvParams of a variant: AVP swaps in the paper's TD-MPC AVP reward clips."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown TD-MPC2 variant {variant!r}; choose one of {VARIANTS}")
    if variant != "avp":
        return train_params
    return train_params.replace(
        reward_clips=jnp.asarray(AVP_CLIPS, dtype=train_params.reward_clips.dtype))
