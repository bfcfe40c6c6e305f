"""TD-MPC2 (Hansen et al., ICLR 2024) in pure JAX: world model, MPPI planner, losses, training.

The whole loop (environment, on-device replay, planning, updates) runs inside compiled
``lax`` loops. ``make_trainer(config, env_params)`` is a `x8jax.agents.trainer.Trainer`:
``host_loop.run_training(trainer, keys)`` trains seeds vmapped with progress lines and resume, and
``jax.jit(jax.vmap(make_train(config, env_params)))(keys)`` is the same as one program.
"""

import dataclasses

from x8jax.agents import registry
from x8jax.agents.tdmpc2.config import TDMPC2Config
from x8jax.agents.tdmpc2.planner import (evaluation_policy, plan, planner_policy,
                                         prior_nominal_metrics, prior_policy)
from x8jax.agents.tdmpc2.train import TrainState, make_train, make_trainer
from x8jax.agents.tdmpc2.world_model import init_params, model_functions

AVP_CLIPS = (0.25, 0.25, 0.5)  # the paper's AVP reward clips for TD-MPC (c_phi, c_theta, c_delta)

__all__ = ["AVP_CLIPS", "TDMPC2Config", "evaluation_policy", "plan",
           "planner_policy", "prior_nominal_metrics", "prior_policy", "TrainState",
           "make_train", "make_trainer", "init_params", "model_functions"]

VARIANTS = registry.paper_variants("caps_coef", AVP_CLIPS)
# Ours, `fast` only, for base:
# - a quarter of its episodes on targets in the paper's hard class. Hard was a lottery over
#   seeds, lost on one climbing steep-bank target; so trained, no seed loses it (5 seeds: hard
#   0.140 -> 0.087, the paper's 0.091). AVP flew worse with it (easy 0.029 -> 0.046), so it
#   keeps the paper's uniform targets (docs/results/2026-12-25-tdmpc2-hard-target.md);
# - the paper's 750k frames instead of 400k, and the evaluation planner held within the
#   planner's min_std 0.05 of the prior instead of 0.2: nominal 0.0400 -> 0.0372 and hard
#   0.093 -> 0.084, below the paper's 0.0381 and 0.091, at fluctuation 0.040 against 0.047
#   with 0.2 (docs/results/2026-12-25-tdmpc2-750k.md).
VARIANTS["base"] = dataclasses.replace(VARIANTS["base"], preset_settings={"fast": {
    "edge_targets": 0.25, "total_steps": 750_000, "buffer_size": 750_000, "eval_max_std": 0.05}})

registry.register(registry.Algorithm(
    name="tdmpc2", config_type=TDMPC2Config, make_trainer=make_trainer, policy=evaluation_policy,
    variants=VARIANTS,
    table_variants=("base", "avp"), wind_variant="avp",
    evaluation_extras=prior_nominal_metrics,
    description="TD-MPC2 with MPPI planning over its learned latent model"))
