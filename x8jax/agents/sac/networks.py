"""SAC's networks and the policy they fly.

The actor is a ReLU MLP giving mean and log-std (``log_std = -5 + 3.5 (tanh(x) + 1)``); actions
are ``tanh`` of a Gaussian sample, with the log-prob corrected for the squashing. The twin Qs are
two ReLU MLPs on (observation, action), stacked along a leading axis. The evaluated action is
the deterministic ``tanh(mean)`` (`POLICY`; `SCALED_POLICY` with ``obs_scaling``).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from x8jax.agents.networks import init_mlp, mlp, normal_log_prob
from x8jax.agents.sac.config import SACConfig
from x8jax.task.env import ACTION_SIZE, OBS_SIZE
from x8jax.task.obs_transforms import scale_obs
from x8jax.task.policies import Policy, no_state

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def actor_outputs(actor_params, obs):
    """Mean and log-std (in [-5, 2]) of the pre-tanh Gaussian."""
    out = mlp(actor_params, obs, "relu")
    mean, raw = out[..., :ACTION_SIZE], out[..., ACTION_SIZE:]
    log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(raw) + 1.0)
    return mean, log_std


def sample_action(actor_params, obs, key):
    """A tanh-squashed Gaussian sample and its log-prob (from the pre-tanh sample), with
    CleanRL's squashing correction ``log(1 - tanh(u)^2 + 1e-6)``: what the paper trained with
    (it floors the correction once tanh saturates; distrax's exact ``Tanh`` bijector would change
    the numbers, see `benchmarks.distributions`)."""
    mean, log_std = actor_outputs(actor_params, obs)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)
    action = jnp.tanh(u)
    log_prob = normal_log_prob(u, mean, log_std) - jnp.sum(jnp.log(1.0 - action**2 + 1e-6), -1)
    return action, log_prob


def deterministic_action(actor_params, obs):
    """tanh of the Gaussian mean: the evaluated action, and what CAPS smooths."""
    return jnp.tanh(actor_outputs(actor_params, obs)[0])


def q_values(q_params, obs, action, layer_norm: bool = False):
    """Both Q heads: (2, batch)."""
    x = jnp.concatenate([obs, action], axis=-1)
    return jax.vmap(lambda p: mlp(p, x, "relu", layer_norm)[..., 0])(q_params)


def init_params(key, config: SACConfig) -> dict:
    """PyTorch-default (CleanRL) initialisation; the target Qs start as copies."""
    k_actor, k_q = jax.random.split(key)
    hidden = tuple(config.hidden)
    actor = init_mlp(k_actor, (OBS_SIZE,) + hidden + (2 * ACTION_SIZE,), "torch")
    q = jax.vmap(lambda k: init_mlp(k, (OBS_SIZE + ACTION_SIZE,) + hidden + (1,), "torch"))(
        jax.random.split(k_q, 2))
    return {"actor": actor, "q": q, "q_target": q}


def sac_act(actor_params, policy_state, obs, key):
    """Deterministic action: tanh of the mean."""
    del key
    chex.assert_axis_dimension(obs, -1, OBS_SIZE,
                               custom_message=f"SAC acts on {OBS_SIZE}-value observations")
    return deterministic_action(actor_params, obs), policy_state


POLICY = Policy(init=no_state, act=sac_act)


def scaled_sac_act(actor_params, policy_state, obs, key):
    """`sac_act` on the scaled observation (``obs_scaling``)."""
    return sac_act(actor_params, policy_state, scale_obs(obs), key)


SCALED_POLICY = Policy(init=no_state, act=scaled_sac_act)


def policy_for(config: SACConfig) -> Policy:
    """The `Policy` that flies a trained actor of ``config`` (scaling its observation)."""
    return SCALED_POLICY if config.obs_scaling else POLICY


def agent_obs(config: SACConfig, obs):
    """The observation as the agent sees and stores it."""
    return scale_obs(obs) if config.obs_scaling else obs
