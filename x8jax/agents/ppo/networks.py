"""PPO's networks: separate tanh MLPs for the actor's Gaussian mean and the critic's value, a
state-independent log-std, CleanRL's orthogonal initialisation, and the `Policy` each memory
kind flies (`x8jax.agents.ppo.memory` picks one)."""

from __future__ import annotations

import functools
import math

import chex
import jax.numpy as jnp

from x8jax.agents.memory import flat_history, gru_step, push_history
from x8jax.agents.networks import init_mlp, mlp
from x8jax.task.env import ACTION_SIZE, OBS_SIZE
from x8jax.task.policies import Policy, no_state


def actor_distribution(params, obs):
    """Mean and (broadcast, state-independent) log-std of the Gaussian policy."""
    mean = mlp(params["actor"], obs, "tanh")
    return mean, jnp.broadcast_to(params["log_std"], mean.shape)


def value(params, obs):
    """The critic's state value."""
    return mlp(params["critic"], obs, "tanh")[..., 0]


def init_heads(k_actor, k_critic, inputs: int, hidden: tuple) -> dict:
    """CleanRL's initialisation of the actor and critic MLPs on ``inputs`` values: orthogonal,
    gain sqrt 2; actor head 0.01, critic head 1; log-std 0."""
    gains = (math.sqrt(2.0),) * len(hidden)
    return {"actor": init_mlp(k_actor, (inputs,) + hidden + (ACTION_SIZE,), "orthogonal",
                              gains + (0.01,)),
            "log_std": jnp.zeros((ACTION_SIZE,)),
            "critic": init_mlp(k_critic, (inputs,) + hidden + (1,), "orthogonal",
                               gains + (1.0,))}


def check_observation(obs) -> None:
    chex.assert_axis_dimension(obs, -1, OBS_SIZE,
                               custom_message=f"PPO acts on {OBS_SIZE}-value observations")


def ppo_act(actor_params, policy_state, obs, key):
    """Deterministic action: the Gaussian mean, clipped to [-1, 1]."""
    del key
    check_observation(obs)
    return jnp.clip(mlp(actor_params, obs, "tanh"), -1.0, 1.0), policy_state


POLICY = Policy(init=no_state, act=ppo_act)


@functools.lru_cache(maxsize=None)
def history_policy(length: int) -> Policy:
    """The MLP acting on the last ``length`` observations; its state is the buffer and whether
    the next observation starts the episode."""
    def init(key):
        del key
        dtype = jnp.zeros(()).dtype
        return jnp.zeros((length, OBS_SIZE), dtype), jnp.asarray(True)

    def act(actor_params, policy_state, obs, key):
        del key
        check_observation(obs)
        buffer = push_history(policy_state[0], obs, policy_state[1])
        action = jnp.clip(mlp(actor_params, flat_history(buffer), "tanh"), -1.0, 1.0)
        return action, (buffer, jnp.asarray(False))

    return Policy(init=init, act=act)


@functools.lru_cache(maxsize=None)
def gru_policy(size: int) -> Policy:
    """The GRU actor: parameters ``{"memory", "head"}``, state its hidden vector (zero at the
    episode start)."""
    def init(key):
        del key
        return jnp.zeros((size,), jnp.zeros(()).dtype)

    def act(actor_params, hidden, obs, key):
        del key
        check_observation(obs)
        hidden = gru_step(actor_params["memory"], hidden, obs)
        return jnp.clip(mlp(actor_params["head"], hidden, "tanh"), -1.0, 1.0), hidden

    return Policy(init=init, act=act)
