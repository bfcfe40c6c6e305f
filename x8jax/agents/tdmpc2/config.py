"""TD-MPC2 settings: one frozen, hashable dataclass; presets paper, small, fast, quick and tiny.

Every field is static (sizes, counts and coefficients are compiled into the program), so a config
can key caches (the evaluation's compiled rollout is reused per config); TD-MPC2 has no vmappable
hyperparameters. ``TDMPC2Config.preset(name, **overrides)`` as PPO's and SAC's configs
(`x8jax.agents.config.PresetConfig`). The variants (base, AVP's reward, CAPS's ``caps_coef``
on the policy prior) are TD-MPC2's registry entry (`x8jax.agents.tdmpc2`).
"""

from __future__ import annotations

import dataclasses
import numbers

from x8jax.agents.config import PresetConfig, added_later, check_positive

# Named discounts: "heuristic" is TD-MPC2's episode-length rule, which the paper's code applied
# (0.995 for its 2000-step episodes); "table5" is the value the paper's Table 5 lists.
DISCOUNT_NAMES = ("heuristic", "table5")
TABLE5_DISCOUNT = 0.99
# TD-MPC2's rule: gamma = clip((T / denom - 1) / (T / denom), min, max), T in decisions.
HEURISTIC_DENOM, HEURISTIC_MIN, HEURISTIC_MAX = 5.0, 0.95, 0.995

# What the evaluation flies: "elite" is the reference's planner (one elite drawn with the
# weights); ours: "mean" (the planner's weighted mean of the elites, MPPI's own output) and
# "prior" (the policy prior's tanh(mean) alone, no planning).
EVAL_ACTIONS = ("elite", "mean", "prior")

# Where each plan's sampling mean starts: "shifted", the reference's warm start (the previous
# plan's mean shifted by one step), or "prior" (ours), the policy prior's deterministic action
# sequence, so that with a small max_std the search stays near the prior (docs/tdmpc2.md).
PLAN_STARTS = ("shifted", "prior")

# What acts while training: "planner", the reference's exploring MPPI plan, or "prior" (ours),
# an action sampled from the policy prior, which skips the plan (the evaluation still plans).
COLLECTORS = ("planner", "prior")

# The planner's four sizes, its search radius and its start; each has an evaluation twin named
# "eval_" + it.
PLANNER_FIELDS = ("num_samples", "num_elites", "num_pi_trajs", "iterations", "max_std",
                  "plan_start")


def heuristic_discount(decisions_per_episode: int) -> float:
    """TD-MPC2's discount for episodes of this many decisions (0.995 for 2000)."""
    frac = decisions_per_episode / HEURISTIC_DENOM
    return min(max((frac - 1.0) / frac, HEURISTIC_MIN), HEURISTIC_MAX)


@dataclasses.dataclass(frozen=True)
class TDMPC2Config(PresetConfig):
    """Sizes, schedule and coefficients. Defaults are the paper's; see `PRESETS`.

    Training runs in iterations of ``steps_per_iteration`` vector steps (each ``num_envs``
    environments x ``action_repeat`` frames) or as many rounds of burst updates:
    `seed_iterations` of random steps, as many of the burst, then online steps."""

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
    # MPPI planner while training ...
    horizon: int = 3
    iterations: int = 6
    num_samples: int = 512
    num_elites: int = 64
    num_pi_trajs: int = 24
    temperature: float = 0.5
    min_std: float = 0.05
    max_std: float = 2.0
    plan_start: str = "shifted"  # one of PLAN_STARTS; "prior" ours
    # ... and in evaluation (the registry's policy, `evaluation_policy`): the paper's Table 5.
    eval_iterations: int = 6
    eval_num_samples: int = 512
    eval_num_elites: int = 64
    eval_num_pi_trajs: int = 24
    eval_max_std: float = 2.0  # the sampling std at each plan's start, and its cap
    eval_plan_start: str = "shifted"
    eval_action: str = "elite"  # one of EVAL_ACTIONS; "mean", "prior" ours (docs/tdmpc2.md)
    # Schedule and replay. Steps count environment frames (100 Hz) per seed.
    total_steps: int = 750_000
    seed_steps: int = 10_000
    steps_per_iteration: int = 1000  # vector steps; see `env_steps_per_iteration`
    buffer_size: int = 1_000_000  # transitions, over all environments of a seed
    batch_size: int = 256
    # Losses and optimisers.
    discount: float | str = "heuristic"  # a number, or one of DISCOUNT_NAMES; see `gamma`
    episode_length: int = 2000  # frames; what the heuristic discount reads (the paper's episodes)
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
    # Ours, not the paper's (off by default; docs/tdmpc2.md):
    obs_scaling: bool = False  # centre and scale the observation before the encoder
    num_envs: int = 1  # environments per seed, stepped and planned for as one batch
    updates_per_step: int = 1  # updates per vector step (update-to-data ratio x num_envs)
    action_repeat: int = 1  # frames each planned action is held; the model learns k-frame steps
    td_steps: int = 1  # n-step value targets (1: the reference's one-step target)
    collect_with: str = "planner"  # one of COLLECTORS: what acts while training
    # The fraction of training episodes whose target lies at the edge of the range, in the
    # paper's hard class (`AttitudeEnv.draw_target`); the rest are the paper's U(range).
    edge_targets: float = added_later(0.0)
    # > 0: the weight of an L2 penalty on the policy prior's pre-tanh mean, which keeps tanh
    # out of saturation. A prior that collects its own data can lock into a saturated
    # bang-bang cycle, where tanh passes back almost none of Q's gradient (docs/tdmpc2.md).
    prior_mean_coef: float = added_later(0.0)

    PRESETS = {
        # The paper's Table 5 with the 5M model, as its code ran it: the defaults above
        # (discount by the episode-length rule, 0.995; "table5" gives the table's 0.99).
        "paper": {},
        # 100k steps x 2 seeds vmapped in about 40 minutes on a shared 2-core CPU
        # (docs/tdmpc2.md). The evaluation keeps the training planner: the paper's evaluates
        # 8 times the sequences (512 x 6 against 128 x 3), by that ratio about 40 instead of 5
        # minutes per evaluation set here, and measured no better at 40k steps (issue 11).
        "small": {"latent_dim": 64, "enc_dim": 64, "mlp_dim": 64, "num_q": 2, "num_samples": 128,
                  "num_elites": 16, "num_pi_trajs": 8, "iterations": 3,
                  "eval_num_samples": 128, "eval_num_elites": 16, "eval_num_pi_trajs": 8,
                  "eval_iterations": 3, "total_steps": 100_000, "seed_steps": 5_000,
                  "buffer_size": 100_000, "batch_size": 64},
        # Ours: TD-MPC2 as the paper defines it on the `small` model, with 8 environments per
        # seed, each action held 2 frames (50 Hz decisions), one update (batch 128) per vector
        # step of 16 frames, 5-step value targets, the airspeed centred and scaled, 400k frames
        # per seed. While training the policy prior acts (a sample, no plan); the evaluation
        # plans with `small`'s sizes and one refit, each plan started at the prior's
        # deterministic sequence with std 0.2 (the paper's warm start and std 2 let the search
        # exploit the small model's errors), flying the weighted mean of the elites rather than
        # a drawn one. The prior's std has a floor at the planner's min_std (log_std_min -3, the
        # reference's -10): the prior that collects stops exploring without it under the
        # action-variation penalty. The base variant adds edge targets (its registry setting
        # for fast). 5 seeds on 2 CPU devices: base nominal 0.0400, hard 0.093, AVP nominal
        # 0.0459, hard 0.0982, about 16 minutes each with evaluation on a 2-core CPU
        # (docs/results/paper-fast/README.md; one device: docs/results/2026-12-25-tdmpc2-avp.md).
        # Beyond the paper in every one of those settings.
        "fast": {"latent_dim": 64, "enc_dim": 64, "mlp_dim": 64, "num_q": 2, "num_samples": 128,
                 "num_elites": 16, "num_pi_trajs": 8, "iterations": 3,
                 "eval_num_samples": 128, "eval_num_elites": 16, "eval_num_pi_trajs": 8,
                 "eval_iterations": 1, "eval_max_std": 0.2, "eval_plan_start": "prior",
                 "eval_action": "mean", "total_steps": 400_000, "seed_steps": 8_000,
                 "steps_per_iteration": 125, "buffer_size": 400_000, "batch_size": 128,
                 "obs_scaling": True, "num_envs": 8, "action_repeat": 2, "updates_per_step": 1,
                 "td_steps": 5, "collect_with": "prior", "log_std_min": -3.0},
        # The experiments' quick sweep, sized by cost: the planner flies every step of up to 8
        # evaluation sets, so evaluation keeps this small planner. 10k steps are too few to
        # learn this task (docs/tdmpc2.md): pipeline figures only.
        "quick": {"latent_dim": 32, "enc_dim": 32, "mlp_dim": 32, "num_q": 2, "num_bins": 21,
                  "num_samples": 32, "num_elites": 4, "num_pi_trajs": 2, "iterations": 2,
                  "eval_num_samples": 32, "eval_num_elites": 4, "eval_num_pi_trajs": 2,
                  "eval_iterations": 2, "total_steps": 10_000, "seed_steps": 1_000,
                  "steps_per_iteration": 500, "buffer_size": 10_000, "batch_size": 64},
        # Unit tests: seconds to compile and run (a small evaluation planner too); iterations
        # of 5 steps fit the tests' budgets (500 seed steps, 505 in all).
        "tiny": {"latent_dim": 16, "enc_dim": 32, "mlp_dim": 32, "num_q": 2, "num_bins": 21,
                 "num_samples": 32, "num_elites": 8, "num_pi_trajs": 4, "iterations": 2,
                 "eval_num_samples": 32, "eval_num_elites": 8, "eval_num_pi_trajs": 4,
                 "eval_iterations": 2, "total_steps": 2_000, "seed_steps": 500,
                 "steps_per_iteration": 5, "buffer_size": 2_000, "batch_size": 32},
    }

    @property
    def gamma(self) -> float:
        """The discount used everywhere: the number given, 0.99 for "table5", or TD-MPC2's
        episode-length rule on ``episode_length / action_repeat`` decisions for "heuristic"."""
        if self.discount == "table5":
            return TABLE5_DISCOUNT
        if self.discount == "heuristic":
            return heuristic_discount(self.episode_length // self.action_repeat)
        return float(self.discount)

    @property
    def window(self) -> int:
        """Steps of each replayed window: the model's horizon, and the n-step targets' reach."""
        return self.horizon + self.td_steps - 1

    def for_evaluation(self) -> "TDMPC2Config":
        """This config with the evaluation planner's settings in the planner's fields."""
        return dataclasses.replace(
            self, **{name: getattr(self, "eval_" + name) for name in PLANNER_FIELDS})

    @property
    def env_steps_per_iteration(self) -> int:
        """Frames per seed in an iteration that steps: vector steps x envs x action repeat."""
        return self.steps_per_iteration * self.num_envs * self.action_repeat

    @property
    def seed_iterations(self) -> int:
        """Iterations of random steps, and as many of the burst of updates after them."""
        return self.seed_steps // self.env_steps_per_iteration

    @property
    def num_iterations(self) -> int:
        return 2 * self.seed_iterations + (self.total_steps - self.seed_steps) // (
            self.env_steps_per_iteration)

    def env_steps_after(self, iterations: int) -> int:
        """Environment frames per seed after ``iterations`` iterations (the burst steps none)."""
        stepping = min(iterations, self.seed_iterations) + max(
            0, iterations - 2 * self.seed_iterations)
        return stepping * self.env_steps_per_iteration

    def validate(self) -> None:
        check_positive(self, "horizon", "batch_size", "steps_per_iteration", "episode_length",
                       "num_envs", "updates_per_step", "action_repeat", "td_steps", "num_samples",
                       "iterations", "eval_num_samples", "eval_iterations", "simnorm_dim")
        if self.latent_dim % self.simnorm_dim:
            raise ValueError(f"latent_dim {self.latent_dim} must be a multiple of simnorm_dim "
                             f"{self.simnorm_dim}")
        for prefix in ("", "eval_"):
            samples = getattr(self, prefix + "num_samples")
            pi_trajs, elites = (getattr(self, prefix + "num_pi_trajs"),
                                getattr(self, prefix + "num_elites"))
            if not 0 <= pi_trajs < samples:
                raise ValueError(f"{prefix}num_pi_trajs {pi_trajs} must lie in [0, "
                                 f"{prefix}num_samples {samples})")
            if not 1 <= elites <= samples:
                raise ValueError(f"{prefix}num_elites {elites} must lie in [1, "
                                 f"{prefix}num_samples {samples}]")
            max_std, start = getattr(self, prefix + "max_std"), getattr(self, prefix + "plan_start")
            if not 0 < self.min_std <= max_std:
                raise ValueError(f"{prefix}max_std {max_std} must be at least min_std "
                                 f"{self.min_std} (> 0)")
            if start not in PLAN_STARTS:
                raise ValueError(f"{prefix}plan_start {start!r} must be one of "
                                 f"{list(PLAN_STARTS)}")
        for name, allowed in (("collect_with", COLLECTORS), ("eval_action", EVAL_ACTIONS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} {getattr(self, name)!r} must be one of {list(allowed)}")
        if self.num_q < 2:
            raise ValueError(f"num_q must be at least 2 (two heads are drawn), got {self.num_q}")
        if isinstance(self.discount, str):
            if self.discount not in DISCOUNT_NAMES:
                raise ValueError(f"discount {self.discount!r} is not a number in (0, 1] nor one "
                                 f"of {list(DISCOUNT_NAMES)}")
        elif (isinstance(self.discount, bool) or not isinstance(self.discount, numbers.Real)
              or not 0 < self.discount <= 1):
            raise ValueError(f"discount {self.discount!r} must be a number in (0, 1] or one of "
                             f"{list(DISCOUNT_NAMES)}")
        if not self.horizon <= self.seed_steps <= self.total_steps:
            raise ValueError(f"seed_steps {self.seed_steps} must lie in [horizon {self.horizon}, "
                             f"total_steps {self.total_steps}]")
        per_iteration = self.env_steps_per_iteration
        if self.seed_steps % per_iteration or self.total_steps % per_iteration:
            raise ValueError(
                f"steps_per_iteration x num_envs x action_repeat = {self.steps_per_iteration} x "
                f"{self.num_envs} x {self.action_repeat} = {per_iteration} must divide "
                f"seed_steps = {self.seed_steps} and total_steps = {self.total_steps}")
        if self.buffer_size // self.num_envs < self.window + 1:
            raise ValueError(f"buffer_size {self.buffer_size} must hold more than horizon + "
                             f"td_steps - 1 = {self.window} steps of each of num_envs "
                             f"{self.num_envs} environments")
