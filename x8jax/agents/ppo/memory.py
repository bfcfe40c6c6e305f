"""PPO's memory kinds (ours, beyond the paper; ``PPOConfig.memory``), one strategy object each.

`memory_for(config)` picks the strategy once; the trainer calls only its methods, so the
rollout, the batches and the loss hold no test of the kind. Each strategy says how to
initialise the parameters, what each environment carries between steps (``initial``, ``read``,
``next_start``), what the rollout records, how the rollout becomes a training batch and which
forward pass the loss runs over it (`losses.feedforward` or `losses.recurrent`), and the
`Policy` that flies the trained actor. The cells themselves are `x8jax.agents.memory`'s.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from x8jax.agents.memory import flat_history, gru_step, init_gru, push_history
from x8jax.agents.ppo.config import PPOConfig
from x8jax.agents.ppo.losses import feedforward, recurrent, sequence_batch, training_batch
from x8jax.agents.ppo.networks import POLICY, gru_policy, history_policy, init_heads
from x8jax.task.env import OBS_SIZE
from x8jax.task.policies import Policy


@dataclasses.dataclass(frozen=True)
class NoMemory:
    """``"none"``, the paper's MLP: both networks read the current observation; nothing is
    carried, so the memory and the episode starts are ``()``."""

    forward = staticmethod(feedforward)  # the loss's pass over `batch`'s output
    input_size = OBS_SIZE  # the MLPs' input

    @property
    def policy(self) -> Policy:
        return POLICY

    def init_params(self, key, hidden: tuple) -> dict:
        """``{"actor", "log_std", "critic"}``, the MLPs on `input_size` values."""
        k_actor, k_critic = jax.random.split(key)
        return init_heads(k_actor, k_critic, self.input_size, tuple(hidden))

    def actor_params(self, params: dict):
        """What `policy` flies."""
        return params["actor"]

    def initial(self, num_envs: int):
        """Each environment's (memory, episode start) before its first step."""
        return (), ()

    def read(self, params: dict, memory, obs, start):
        """The memory after observing ``obs`` (batched over environments; reset first where
        ``start``), and the actor's and the critic's MLP inputs."""
        return memory, obs, obs

    def next_start(self, done):
        """What the carry holds for "the next step starts an episode"."""
        return ()

    def record(self, obs, actor_in, memory_in, start) -> dict:
        """What the rollout keeps of a step for `batch`: here the actor's inputs."""
        return {"obs": actor_in}

    def batch(self, params: dict, traj: dict, last_critic_in, hyper, truncation_bootstrap: str):
        """The (T, N) rollout as the update's batch, shuffled along its leading axis."""
        return training_batch(params, traj, last_critic_in, hyper, truncation_bootstrap)


@dataclasses.dataclass(frozen=True)
class History(NoMemory):
    """``"history"``: both MLPs read the last ``length`` observations stacked (oldest first,
    filled with the first one at an episode start), trained as the plain MLP on those inputs."""

    length: int

    @property
    def input_size(self) -> int:
        return OBS_SIZE * self.length

    @property
    def policy(self) -> Policy:
        return history_policy(self.length)

    def initial(self, num_envs: int):
        dtype = jnp.zeros(()).dtype
        return jnp.zeros((num_envs, self.length, OBS_SIZE), dtype), jnp.ones((num_envs,), bool)

    def read(self, params: dict, memory, obs, start):
        memory = push_history(memory, obs, start)
        return memory, flat_history(memory), flat_history(memory)

    def next_start(self, done):
        return done


@dataclasses.dataclass(frozen=True)
class GRU:
    """``"gru"``: a GRU (after a tanh embedding) under each MLP head. The rollout stores the
    raw observations, the hidden states entering each step and the episode starts; the update
    cuts each environment's rollout into sequences of ``sequence_length`` steps, shuffles whole
    sequences and re-runs the GRUs from their stored states (zeroed at every episode start, as
    in acting). CAPS compares consecutive means inside a sequence."""

    size: int
    sequence_length: int
    forward = staticmethod(recurrent)

    @property
    def policy(self) -> Policy:
        return gru_policy(self.size)

    def init_params(self, key, hidden: tuple) -> dict:
        """The MLPs' first hidden width is each GRU's embedding, and the heads read its state:
        ``{"actor", "log_std", "critic", "actor_memory", "critic_memory"}``."""
        hidden = tuple(hidden)
        k_actor, k_critic = jax.random.split(key)
        k_actor, k_actor_memory = jax.random.split(k_actor)
        k_critic, k_critic_memory = jax.random.split(k_critic)
        memories = {name: init_gru(k, OBS_SIZE, hidden[0], self.size)
                    for name, k in (("actor_memory", k_actor_memory),
                                    ("critic_memory", k_critic_memory))}
        return {**init_heads(k_actor, k_critic, self.size, hidden[1:]), **memories}

    def actor_params(self, params: dict):
        return {"memory": params["actor_memory"], "head": params["actor"]}

    def initial(self, num_envs: int):
        dtype = jnp.zeros(()).dtype
        return (jnp.zeros((num_envs, self.size), dtype),) * 2, jnp.ones((num_envs,), bool)

    def read(self, params: dict, memory, obs, start):
        actor_h, critic_h = (jnp.where(start[..., None], 0.0, h) for h in memory)
        memory = (gru_step(params["actor_memory"], actor_h, obs),
                  gru_step(params["critic_memory"], critic_h, obs))
        return memory, memory[0], memory[1]

    def next_start(self, done):
        return done

    def record(self, obs, actor_in, memory_in, start) -> dict:
        return {"obs": obs, "start": start, "memory_in": memory_in}

    def batch(self, params: dict, traj: dict, last_critic_in, hyper, truncation_bootstrap: str):
        return sequence_batch(params, traj, last_critic_in, hyper, self.sequence_length,
                              truncation_bootstrap)


def memory_for(config: PPOConfig):
    """The strategy of ``config.memory`` (one of `x8jax.agents.memory.MEMORIES`)."""
    if config.memory == "history":
        return History(config.history_length)
    if config.memory == "gru":
        return GRU(config.gru_size, config.sequence_length)
    return NoMemory()


# The strategy's answers for callers that hold a config (the registry, checkpoints, tests).

def policy_for(config: PPOConfig) -> Policy:
    """The `Policy` that flies a trained actor of ``config``'s memory."""
    return memory_for(config).policy


def init_params(key, config: PPOConfig) -> dict:
    """Initial parameters of ``config``'s networks (`NoMemory.init_params`, `GRU.init_params`)."""
    return memory_for(config).init_params(key, config.hidden)


def actor_params(config: PPOConfig, params: dict):
    """What `policy_for(config)` flies: the actor MLP, with its GRU for memory="gru"."""
    return memory_for(config).actor_params(params)


def read_memory(config: PPOConfig, params: dict, memory, obs, start):
    """`NoMemory.read` of ``config``'s memory."""
    return memory_for(config).read(params, memory, obs, start)
