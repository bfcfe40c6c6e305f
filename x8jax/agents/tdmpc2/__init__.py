"""TD-MPC2 (Hansen et al., ICLR 2024) in pure JAX: world model, MPPI planner, losses, training.

The whole loop (environment, on-device replay, planning, updates) runs inside compiled
``lax`` loops; ``jax.jit(jax.vmap(make_train(config, env_params)))(keys)`` trains seeds at once.
"""

from x8jax.agents.tdmpc2.config import (PRESETS, VARIANTS, TDMPC2Config, get_config,
                                        train_params_for)
from x8jax.agents.tdmpc2.planner import plan, planner_policy, prior_policy
from x8jax.agents.tdmpc2.train import (Phases, ReplayBuffer, TrainState, compiled_phases,
                                       make_phases, make_train, train_seeds)
from x8jax.agents.tdmpc2.world_model import init_params, model_functions

__all__ = ["PRESETS", "VARIANTS", "TDMPC2Config", "get_config", "train_params_for", "plan",
           "planner_policy", "prior_policy", "Phases", "ReplayBuffer", "TrainState",
           "compiled_phases", "make_phases", "make_train", "train_seeds", "init_params",
           "model_functions"]
