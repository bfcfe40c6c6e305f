"""SAC as the paper ran it (CleanRL's continuous SAC), with CAPS as an option, in one program.

Twin Qs, a tanh-squashed Gaussian actor, an autotuned entropy temperature and delayed policy
updates, trained from an on-device replay buffer; AVP is a reward setting of the environment.
``make_trainer(config, env_params)`` is a `x8jax.agents.trainer.Trainer`, and
``jax.jit(jax.vmap(make_train(config, env_params)))(keys)`` trains seeds as one program.

Layout, as Brax's agents: `config` (`SACHyper`, `SACConfig` and its presets), `networks` (actor,
twin Qs, the evaluated `POLICY`), `losses` (twin-Q, actor with CAPS, temperature) and `train`
(the state, the update steps, the environment step and the training loop).
"""

import dataclasses

from x8jax.agents import registry
from x8jax.agents.sac.config import SACConfig, SACHyper
from x8jax.agents.sac.losses import actor_loss, q_loss, temperature_loss
from x8jax.agents.sac.networks import (LOG_STD_MAX, LOG_STD_MIN, POLICY, SCALED_POLICY,
                                       actor_outputs, agent_obs, deterministic_action,
                                       init_params, policy_for, q_values, sample_action)
from x8jax.agents.sac.train import (SACState, env_step, initial_state, make_train, make_trainer,
                                    mirror_half, n_step_transition)

AVP_CLIPS = (0.25, 0.25, 0.5)  # the paper's AVP reward clips for SAC (c_phi, c_theta, c_delta)

__all__ = ["AVP_CLIPS", "SACConfig", "SACHyper", "actor_loss", "q_loss", "temperature_loss",
           "LOG_STD_MAX", "LOG_STD_MIN", "POLICY", "SCALED_POLICY", "actor_outputs", "agent_obs",
           "deterministic_action", "init_params", "policy_for", "q_values", "sample_action",
           "SACState", "env_step", "initial_state", "make_train", "make_trainer", "mirror_half",
           "n_step_transition"]

VARIANTS = registry.paper_variants("caps_lambda", AVP_CLIPS)
# Ours, `fast` only: AVP learns with 5-step targets, not fast's 20. Its reward charges every
# action change, and 20 steps of the exploring actor's changes drown the one the target is
# for: 5 seeds flew easy / medium / hard 0.0909 / 0.1170 / 0.1613 with 20 steps, 0.0526 /
# 0.0821 / 0.2184 with 5 (docs/sac.md, "AVP").
VARIANTS["avp"] = dataclasses.replace(VARIANTS["avp"], preset_settings={"fast": {"n_step": 5}})

registry.register(registry.Algorithm(
    name="sac", config_type=SACConfig, make_trainer=make_trainer,
    policy=policy_for, variants=VARIANTS,
    wind_variant="caps", description="SAC as the paper's CleanRL code ran it"))
