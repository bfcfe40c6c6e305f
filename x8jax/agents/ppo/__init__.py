"""PPO as the paper ran it (CleanRL's continuous PPO), with CAPS as an option, in one program.

The policy is a Gaussian with a state-independent log-std and **no tanh squashing**: the sample
is clipped by the environment, its log-prob is that of the unclipped sample. Separate tanh actor
and critic MLPs (orthogonal init). Rewards are normalised as gymnasium's ``NormalizeReward``
(`x8jax.agents.normalization`). Truncated episodes bootstrap from the value of the episode's
last observation (``info["final_obs"]``); only termination cuts the bootstrap. The paper's code
did otherwise (``truncation_bootstrap="next_episode"``, opt-in): with gymnasium's same-step
auto-reset and a GAE cut by termination only, a truncated episode bootstraps from the value of
the next episode's first observation and its GAE trace runs on into that episode. CAPS adds
``caps_lambda * mean((mu(s_t) - mu(s_t+1))^2)`` to the loss, with ``s_t+1 = s_t`` at episode ends.
AVP is a reward setting of the environment (``env_params.reward_clips``). Memory (ours):
``memory="history"`` stacks the last observations, ``memory="gru"`` puts a GRU under each head.

Layout, as Brax's: `config` (`PPOConfig`, `PPOHyper`), `networks` (the MLPs, their init, the
policies that fly them), `losses` (GAE, the training batches, the forward passes, `ppo_loss`),
`memory` (one strategy per memory kind, picked by `memory_for`), `train` (`rollout`, the update
steps and `make_trainer`). ``make_train(config, env_params) -> train(key, hyper=None)``;
``jax.jit(jax.vmap(train))(keys)`` trains every seed at once, and a batch of `PPOHyper` values
vmaps hyperparameters beside them.
"""

from x8jax.agents import registry
from x8jax.agents.ppo.config import TRUNCATION_BOOTSTRAPS, PPOConfig, PPOHyper
from x8jax.agents.ppo.losses import (advantages_and_returns, feedforward, ppo_loss, recurrent,
                                     sequence_batch, training_batch)
from x8jax.agents.ppo.memory import (GRU, History, NoMemory, actor_params, init_params,
                                     memory_for, policy_for, read_memory)
from x8jax.agents.ppo.networks import (POLICY, actor_distribution, gru_policy, history_policy,
                                       value)
from x8jax.agents.ppo.train import PPOState, make_train, make_trainer, optimizer, rollout

AVP_CLIPS = (0.45, 0.45, 0.1)  # the paper's AVP reward clips for PPO (c_phi, c_theta, c_delta)

PAPER_VARIANTS = registry.paper_variants("caps_lambda", AVP_CLIPS)
# Ours: each paper variant with a memory, named "hist", "hist-caps", "gru-avp", ...
MEMORY_VARIANTS = registry.memory_variants(PAPER_VARIANTS, {"hist": "history", "gru": "gru"})

__all__ = ["AVP_CLIPS", "GRU", "History", "MEMORY_VARIANTS", "NoMemory", "PAPER_VARIANTS",
           "POLICY", "PPOConfig", "PPOHyper", "PPOState", "TRUNCATION_BOOTSTRAPS",
           "actor_distribution", "actor_params", "advantages_and_returns", "feedforward",
           "gru_policy", "history_policy", "init_params", "make_train", "make_trainer",
           "memory_for", "optimizer", "policy_for", "ppo_loss", "read_memory", "recurrent",
           "rollout", "sequence_batch", "training_batch", "value"]

registry.register(registry.Algorithm(
    name="ppo", config_type=PPOConfig, make_trainer=make_trainer, policy=policy_for,
    variants={**PAPER_VARIANTS, **MEMORY_VARIANTS}, table_variants=tuple(PAPER_VARIANTS),
    wind_variant="caps", description="PPO as the paper's CleanRL code ran it"))
