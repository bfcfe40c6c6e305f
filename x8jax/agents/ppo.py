"""PPO as the paper ran it (CleanRL's continuous PPO), with CAPS as an option, in one program.

One iteration = a rollout of ``num_steps`` steps in ``num_envs`` environments, GAE, then
``update_epochs`` epochs of ``num_minibatches`` shuffled minibatches. The policy is a Gaussian
with a state-independent log-std and **no tanh squashing**: the sample is clipped by the
environment, its log-prob is that of the unclipped sample. Separate tanh actor and critic MLPs
(orthogonal init). Rewards are normalised as gymnasium's ``NormalizeReward``
(`x8jax.agents.normalization`). Truncated episodes bootstrap from the value of the episode's
last observation (``info["final_obs"]``); only termination cuts the bootstrap. The paper's code
did otherwise (``truncation_bootstrap="next_episode"``, opt-in): with gymnasium's same-step
auto-reset and a GAE cut by termination only, a truncated episode bootstraps from the value of
the next episode's first observation and its GAE trace runs on into that episode. CAPS adds
``caps_lambda * mean((mu(s_t) - mu(s_t+1))^2)`` to the loss, with ``s_t+1 = s_t`` at episode ends.
AVP is a reward setting of the environment (``env_params.reward_clips``).

Memory (ours, beyond the paper; `x8jax.agents.memory`): ``memory="history"`` feeds both networks
the last ``history_length`` observations stacked, trained like the plain MLP on its stacked
inputs; ``memory="gru"`` puts a GRU (after a tanh embedding) under each MLP head. The GRU's
rollout stores the hidden state entering each step and whether the step starts an episode; the
update cuts each environment's rollout into sequences of ``sequence_length`` steps and shuffles
whole sequences into minibatches, re-running the GRU from each sequence's stored state (zeroed
at every episode start, as in acting). CAPS compares consecutive means inside a sequence.

``make_train(config, env_params) -> train(key, hyper=None)``; ``jax.jit(jax.vmap(train))(keys)``
trains every seed at once, and a batch of `PPOHyper` values vmaps hyperparameters beside them.

Layout: the networks (`actor_distribution`, `value`, the memory's `read_memory`), the pure loss
(`ppo_loss` over a `feedforward` or `recurrent` forward pass), GAE with the flat
`training_batch` or the GRU's `sequence_batch`, the update steps (`minibatch_step`, `epoch`), the
`rollout`, and `make_trainer` tying them into the training loop.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from x8jax.agents import registry
from x8jax.agents.config import PresetConfig, check_positive
from x8jax.agents.memory import (MEMORIES, flat_history, gru_sequence, gru_step, init_gru,
                                 push_history)
from x8jax.agents.networks import init_mlp, mlp, normal_entropy, normal_log_prob
from x8jax.agents.normalization import RewardNormalizer
from x8jax.agents.trainer import (EpisodeStats, Trainer, adam, finite_obs, make_periodic_eval,
                                  maybe_evaluate, mean_finished, model_hyper, reset_envs,
                                  train_from)
from x8jax.task.env import ACTION_SIZE, OBS_SIZE, AttitudeEnv, EnvParams
from x8jax.task.policies import Policy, no_state

TRUNCATION_BOOTSTRAPS = ("final_obs", "next_episode")  # see `advantages_and_returns`


@struct.dataclass
class PPOHyper:
    """Hyperparameters that may differ between models trained in one program (vmappable)."""

    learning_rate: float = 3e-4  # Adam, linearly annealed to 0 over the updates
    caps_lambda: float = 0.0  # CAPS temporal weight; the paper's CAPS variant uses 0.05
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    clip_coef: float = 0.2  # policy ratio and value clipping
    max_grad_norm: float = 0.5
    gamma: float = 0.99  # also the reward normaliser's discount
    gae_lambda: float = 0.95


@dataclasses.dataclass(frozen=True)
class PPOConfig(PresetConfig):
    """Sizes and switches (static). Defaults are the paper's; see `PRESETS`."""

    num_envs: int = 6
    num_steps: int = 2048  # per environment per update
    total_timesteps: int = 750_000  # updates = total // (num_envs * num_steps)
    num_minibatches: int = 32
    update_epochs: int = 10
    hidden: tuple = (64, 64)
    anneal_lr: bool = True
    normalize_reward: bool = True
    return_reset_on_truncation: bool = False  # see x8jax.agents.normalization
    # What a truncated (time-limit) episode's GAE bootstraps from: "final_obs", its own last
    # observation (and the trace stops); "next_episode", the paper's code: the next episode's
    # first observation, the trace running on (module docstring).
    truncation_bootstrap: str = "final_obs"
    eval_every: int = 10  # updates between periodic evaluations (and after the last)
    eval_targets: int = 4  # per reference set (easy, medium)
    eval_steps: int = 1000
    # Ours (x8jax.agents.memory): "none" is the paper's MLP; "history" or "gru".
    memory: str = "none"
    history_length: int = 8  # observations stacked by memory="history" (80 ms at 100 Hz)
    gru_size: int = 64  # GRU hidden state
    # GRU training sequences (divides num_steps): 32 steps (0.32 s) of backpropagation through
    # time; the state carries on from the rollout beyond them. The GRU's steps are sequential,
    # so the update's time grows with the length (docs/robustness.md).
    sequence_length: int = 32
    hyper: PPOHyper = PPOHyper()

    PRESETS = {
        "paper": {},
        # The sweeps' `fast` preset: PPO's paper settings already train 5 seeds in minutes.
        "fast": {},
        # About a fifth of the paper's budget: a few minutes for 2 seeds on a 2-core CPU.
        "quick": {"num_steps": 1024, "total_timesteps": 153_600, "eval_every": 5,
                  "eval_steps": 500},
        # Seconds: smoke runs of the whole pipeline (tests); the policy barely moves.
        "tiny": {"num_envs": 2, "num_steps": 128, "total_timesteps": 2 * 128 * 8,
                 "num_minibatches": 2, "update_epochs": 2, "eval_every": 4, "eval_targets": 1,
                 "eval_steps": 200},
    }

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def num_updates(self) -> int:
        return self.total_timesteps // self.batch_size

    def validate(self) -> None:
        check_positive(self, "num_envs", "num_steps", "total_timesteps", "num_minibatches",
                       "update_epochs", "eval_every", "eval_targets", "eval_steps")
        if self.batch_size % self.num_minibatches:
            raise ValueError(f"num_envs * num_steps = {self.batch_size} must be divisible by "
                             f"num_minibatches = {self.num_minibatches}")
        if self.num_updates < 1:
            raise ValueError(f"total_timesteps = {self.total_timesteps} is below one update of "
                             f"num_envs * num_steps = {self.batch_size} steps")
        if self.memory not in MEMORIES:
            raise ValueError(f"unknown memory {self.memory!r}; choose one of {MEMORIES}")
        if self.truncation_bootstrap not in TRUNCATION_BOOTSTRAPS:
            raise ValueError(f"unknown truncation_bootstrap {self.truncation_bootstrap!r}; "
                             f"choose one of {TRUNCATION_BOOTSTRAPS}")
        check_positive(self, "history_length", "gru_size", "sequence_length")
        if self.memory == "gru":
            sequences, rest = divmod(self.num_steps, self.sequence_length)
            if rest or (sequences * self.num_envs) % self.num_minibatches:
                raise ValueError(
                    f"memory='gru' trains on sequences: num_steps = {self.num_steps} must be a "
                    f"multiple of sequence_length = {self.sequence_length}, and the "
                    f"num_envs * num_steps / sequence_length sequences a multiple of "
                    f"num_minibatches = {self.num_minibatches}")

    @property
    def input_size(self) -> int:
        """The MLP actor's and critic's input: one observation, or the stacked history."""
        return OBS_SIZE * (self.history_length if self.memory == "history" else 1)


@struct.dataclass
class PPOState:
    params: dict  # {"actor": mlp, "log_std": (2,), "critic": mlp}
    opt_state: optax.OptState
    env_state: object
    obs: jnp.ndarray  # (num_envs, 14)
    normalizer: RewardNormalizer
    episodes: EpisodeStats
    key: jnp.ndarray
    hyper: PPOHyper
    # Memory per environment (`initial_memory`; () for the plain MLP) and whether its next
    # step starts an episode.
    memory: object = ()
    episode_start: object = ()


def actor_distribution(params, obs):
    """Mean and (broadcast, state-independent) log-std of the Gaussian policy."""
    mean = mlp(params["actor"], obs, "tanh")
    return mean, jnp.broadcast_to(params["log_std"], mean.shape)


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


def policy_for(config: PPOConfig) -> Policy:
    """The `Policy` that flies a trained actor of ``config``'s memory."""
    if config.memory == "history":
        return history_policy(config.history_length)
    if config.memory == "gru":
        return gru_policy(config.gru_size)
    return POLICY


def init_params(key, config: PPOConfig) -> dict:
    """CleanRL's initialisation: orthogonal, gain sqrt 2; actor head 0.01, critic head 1. With
    a GRU, the first hidden width is its embedding and the heads start from its state."""
    k_actor, k_critic = jax.random.split(key)
    hidden = tuple(config.hidden)
    if config.memory == "gru":
        k_actor, k_actor_memory = jax.random.split(k_actor)
        k_critic, k_critic_memory = jax.random.split(k_critic)
        memories = {name: init_gru(k, OBS_SIZE, hidden[0], config.gru_size)
                    for name, k in (("actor_memory", k_actor_memory),
                                    ("critic_memory", k_critic_memory))}
        inputs, hidden = config.gru_size, hidden[1:]
    else:
        memories, inputs = {}, config.input_size
    gains = (math.sqrt(2.0),) * len(hidden)
    return {"actor": init_mlp(k_actor, (inputs,) + hidden + (ACTION_SIZE,), "orthogonal",
                              gains + (0.01,)),
            "log_std": jnp.zeros((ACTION_SIZE,)),
            "critic": init_mlp(k_critic, (inputs,) + hidden + (1,), "orthogonal",
                               gains + (1.0,)), **memories}


def actor_params(config: PPOConfig, params: dict):
    """What `policy_for(config)` flies: the actor MLP, with its GRU for memory="gru"."""
    if config.memory == "gru":
        return {"memory": params["actor_memory"], "head": params["actor"]}
    return params["actor"]


def initial_memory(config: PPOConfig, num_envs: int):
    """Each environment's memory before its first step: () for the plain MLP, else a zero
    history buffer or zero (actor, critic) GRU states, all marked as episode starts."""
    dtype = jnp.zeros(()).dtype
    if config.memory == "history":
        memory = jnp.zeros((num_envs, config.history_length, OBS_SIZE), dtype)
    elif config.memory == "gru":
        memory = (jnp.zeros((num_envs, config.gru_size), dtype),) * 2
    else:
        return (), ()
    return memory, jnp.ones((num_envs,), bool)


def read_memory(config: PPOConfig, params: dict, memory, obs, start):
    """The memory after observing ``obs`` (batched over environments), and the actor's and the
    critic's MLP inputs: the observation itself, the stacked history, or each GRU's state
    (zeroed first where ``start``)."""
    if config.memory == "history":
        memory = push_history(memory, obs, start)
        return memory, flat_history(memory), flat_history(memory)
    if config.memory == "gru":
        actor_h, critic_h = (jnp.where(start[..., None], 0.0, h) for h in memory)
        memory = (gru_step(params["actor_memory"], actor_h, obs),
                  gru_step(params["critic_memory"], critic_h, obs))
        return memory, memory[0], memory[1]
    return memory, obs, obs


def value(params, obs):
    """The critic's state value."""
    return mlp(params["critic"], obs, "tanh")[..., 0]


def optimizer(hyper: PPOHyper, learning_rate):
    """Adam (eps 1e-5) after global-norm gradient clipping, at ``learning_rate``."""
    return adam(learning_rate, 1e-5, hyper.max_grad_norm)


def feedforward(params, batch):
    """The MLPs on a flat batch: (mean, log-std, value, CAPS term against the next inputs)."""
    mean, log_std = actor_distribution(params, batch["obs"])
    caps = jnp.mean((mean - mlp(params["actor"], batch["caps_next_obs"], "tanh")) ** 2)
    return mean, log_std, value(params, batch["obs"]), caps


def recurrent(params, batch):
    """The GRU networks re-run over a batch of sequences (`sequence_batch`, leading axes
    (sequences, steps)); CAPS compares each step's mean with the next one's in its sequence,
    counting zero where the next step starts an episode or the sequence ends."""
    obs, start = (jnp.swapaxes(batch[k], 0, 1) for k in ("obs", "start"))  # time major
    both = jax.tree.map(lambda a, c: jnp.stack([a, c]), params["actor_memory"],
                        params["critic_memory"])
    # One scan for both networks (a leading axis of 2): half the sequential steps.
    actor_in, critic_in = jax.vmap(gru_sequence, in_axes=(0, 0, None, None))(
        both, jnp.stack(batch["memory_in"]), obs, start)
    mean, log_std = actor_distribution(params, jnp.swapaxes(actor_in, 0, 1))
    same_episode = ~batch["start"][:, 1:, None]
    change = jnp.where(same_episode, (mean[:, :-1] - mean[:, 1:]) ** 2, 0.0)
    caps = change.sum() / mean.size
    return mean, log_std, value(params, jnp.swapaxes(critic_in, 0, 1)), caps


def ppo_loss(params, batch, hyper: PPOHyper, forward=feedforward):
    """Clipped surrogate + clipped value loss - entropy bonus + CAPS temporal term."""
    mean, log_std, new_value, caps = forward(params, batch)
    log_ratio = normal_log_prob(batch["action"], mean, log_std) - batch["log_prob"]
    ratio = jnp.exp(log_ratio)
    adv = batch["advantage"]
    adv = (adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)
    clip = hyper.clip_coef
    pg_loss = jnp.maximum(-adv * ratio, -adv * jnp.clip(ratio, 1 - clip, 1 + clip)).mean()
    clipped_value = batch["value"] + jnp.clip(new_value - batch["value"], -clip, clip)
    v_loss = 0.5 * jnp.maximum((new_value - batch["return"]) ** 2,
                               (clipped_value - batch["return"]) ** 2).mean()
    entropy = normal_entropy(log_std).mean()
    total = pg_loss - hyper.ent_coef * entropy + hyper.vf_coef * v_loss + hyper.caps_lambda * caps
    info = {"pg_loss": pg_loss, "v_loss": v_loss, "entropy": entropy, "caps_loss": caps,
            "approx_kl": ((ratio - 1) - log_ratio).mean(),
            "clip_fraction": (jnp.abs(ratio - 1) > clip).mean()}
    return total, info


def advantages_and_returns(traj: dict, last_value, hyper: PPOHyper,
                           truncation_bootstrap: str = "final_obs"):
    """GAE over a (T, N) rollout. ``"final_obs"``: where an episode ended, the next value is that
    of its final observation (a truncation bootstraps), zeroed only on termination, and the trace
    stops there. ``"next_episode"`` (the paper's code): the next value is always the next step's
    (after an end, the fresh episode's first observation), and only termination zeroes it and
    stops the trace."""
    following = jnp.concatenate([traj["value"][1:], last_value[None]])
    if truncation_bootstrap == "next_episode":
        next_value, stops = following, traj["terminated"]
    else:
        next_value, stops = jnp.where(traj["done"], traj["final_value"], following), traj["done"]
    not_terminal = 1.0 - traj["terminated"].astype(next_value.dtype)
    delta = traj["reward"] + hyper.gamma * next_value * not_terminal - traj["value"]
    carry_on = 1.0 - stops.astype(delta.dtype)

    def backward(following, x):
        delta_t, carry_t = x
        adv = delta_t + hyper.gamma * hyper.gae_lambda * carry_t * following
        return adv, adv

    _, adv = jax.lax.scan(backward, jnp.zeros_like(last_value), (delta, carry_on), reverse=True)
    return adv, adv + traj["value"]


def with_final_value(params, traj: dict, truncation_bootstrap: str) -> dict:
    """The rollout with its final observations' values, where the GAE bootstraps from them."""
    if truncation_bootstrap == "next_episode":
        return traj
    return {**traj, "final_value": value(params, traj["final_obs"])}


def training_batch(params, traj: dict, last_obs, hyper: PPOHyper,
                   truncation_bootstrap: str = "final_obs") -> dict:
    """A (T, N) rollout as one flat batch: advantages, returns, and CAPS's next observations
    (the observation itself where the episode ended)."""
    traj = with_final_value(params, traj, truncation_bootstrap)
    advantage, returns = advantages_and_returns(traj, value(params, last_obs), hyper,
                                                truncation_bootstrap)
    following_obs = jnp.concatenate([traj["obs"][1:], last_obs[None]])
    batch = {"obs": traj["obs"], "action": traj["action"], "log_prob": traj["log_prob"],
             "value": traj["value"], "advantage": advantage, "return": returns,
             "caps_next_obs": jnp.where(traj["done"][..., None], traj["obs"], following_obs)}
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)


def sequence_batch(params, traj: dict, last_critic_in, hyper: PPOHyper, length: int,
                   truncation_bootstrap: str = "final_obs") -> dict:
    """A (T, N) GRU rollout as (N * T / length) sequences of ``length`` steps, each with the
    hidden states entering its first step; advantages and returns as `training_batch`'s."""
    traj = with_final_value(params, traj, truncation_bootstrap)
    advantage, returns = advantages_and_returns(traj, value(params, last_critic_in), hyper,
                                                truncation_bootstrap)
    steps = {"obs": traj["obs"], "start": traj["start"], "action": traj["action"],
             "log_prob": traj["log_prob"], "value": traj["value"], "advantage": advantage,
             "return": returns}

    def sequences(x):  # (T, N, ...) -> (T / length * N, length, ...), sequence c * N + n
        x = x.reshape((x.shape[0] // length, length) + x.shape[1:])
        return jnp.moveaxis(x, 2, 1).reshape((-1, length) + x.shape[3:])

    first = lambda h: h[::length].reshape((-1,) + h.shape[2:])
    return {**jax.tree.map(sequences, steps), "memory_in": jax.tree.map(first, traj["memory_in"])}


def minibatch_step(tx, hyper: PPOHyper, forward, carry, minibatch):
    """One gradient step on `ppo_loss`; carry = (params, optimizer state)."""
    params, opt_state = carry
    loss = functools.partial(ppo_loss, forward=forward)
    grads, info = jax.grad(loss, has_aux=True)(params, minibatch, hyper)
    updates, opt_state = tx.update(grads, opt_state, params)
    return (optax.apply_updates(params, updates), opt_state), info


def epoch(tx, hyper: PPOHyper, forward, batch: dict, num_minibatches: int, carry, key):
    """One pass over the batch (samples, or whole sequences for the GRU), shuffled, in
    ``num_minibatches`` steps."""
    order = jax.random.permutation(key, jax.tree.leaves(batch)[0].shape[0])
    minibatches = jax.tree.map(
        lambda x: x[order].reshape((num_minibatches, -1) + x.shape[1:]), batch)
    return jax.lax.scan(functools.partial(minibatch_step, tx, hyper, forward), carry,
                        minibatches)


def rollout(env: AttitudeEnv, env_params: EnvParams, config: PPOConfig, state: PPOState, key):
    """``num_steps`` steps of every environment, sampling the policy; returns the final
    (env state, obs, normaliser, episode stats, memory, episode starts) and the (T, N)
    trajectory. Its ``obs`` are the actor's MLP inputs (for the GRU the raw observations, with
    the hidden states entering each step and the episode starts) and its ``final_obs`` the
    critic's inputs for each step's next observation in the same episode."""
    params, hyper = state.params, state.hyper
    step_envs = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    gru = config.memory == "gru"

    def one_step(carry, step_key):
        env_state, obs, normalizer, episodes, memory_in, start = carry
        k_act, k_env = jax.random.split(step_key)
        memory, actor_in, critic_in = read_memory(config, params, memory_in, obs, start)
        mean, log_std = actor_distribution(params, actor_in)
        action = mean + jnp.exp(log_std) * jax.random.normal(k_act, mean.shape, mean.dtype)
        next_obs, env_state, reward, terminated, truncated, info = step_envs(
            jax.random.split(k_env, config.num_envs), env_state, action, env_params)
        done = terminated | truncated
        normalizer, train_reward = normalizer.step(
            reward, terminated, truncated, hyper.gamma, config.normalize_reward,
            config.return_reset_on_truncation)
        episodes, finished_return, finished_length = episodes.step(reward, done)
        final_obs = finite_obs(info["final_obs"])
        record = {"obs": obs if gru else actor_in, "action": action,
                  "log_prob": normal_log_prob(action, mean, log_std),
                  "value": value(params, critic_in), "reward": train_reward,
                  "terminated": terminated, "done": done,
                  "final_obs": read_memory(config, params, memory, final_obs,
                                           jnp.zeros_like(done))[2],
                  "finished_return": finished_return, "finished_length": finished_length}
        if gru:
            record.update(start=start, memory_in=memory_in)
        next_start = () if config.memory == "none" else done
        return (env_state, next_obs, normalizer, episodes, memory, next_start), record

    carry = (state.env_state, state.obs, state.normalizer, state.episodes, state.memory,
             state.episode_start)
    return jax.lax.scan(one_step, carry, jax.random.split(key, config.num_steps))


def make_trainer(config: PPOConfig, env_params: EnvParams, env: AttitudeEnv = AttitudeEnv()):
    """PPO as a `Trainer`: each iteration a rollout, GAE and the epochs of minibatch steps."""
    config.validate()
    num_updates = config.num_updates
    policy = policy_for(config)
    periodic_eval = make_periodic_eval(policy, env_params, config.eval_targets, config.eval_steps)
    gru = config.memory == "gru"
    forward = recurrent if gru else feedforward

    def init(key, hyper: PPOHyper):
        hyper = model_hyper(key, hyper)
        k_params, k_env, k_state = jax.random.split(key, 3)
        params = init_params(k_params, config)
        obs, env_state = reset_envs(env, env_params, k_env, config.num_envs)
        memory, episode_start = initial_memory(config, config.num_envs)
        state = PPOState(params=params,
                         opt_state=optimizer(hyper, hyper.learning_rate).init(params),
                         env_state=env_state, obs=obs,
                         normalizer=RewardNormalizer.create(config.num_envs),
                         episodes=EpisodeStats.create(config.num_envs), key=k_state, hyper=hyper,
                         memory=memory, episode_start=episode_start)
        return state, periodic_eval(actor_params(config, params))

    def update(state: PPOState, index):
        hyper = state.hyper
        key, k_rollout, k_epochs = jax.random.split(state.key, 3)
        (env_state, obs, normalizer, episodes, memory, episode_start), traj = rollout(
            env, env_params, config, state, k_rollout)
        last_critic_in = read_memory(config, state.params, memory, obs, episode_start)[2]
        batch = (sequence_batch(state.params, traj, last_critic_in, hyper,
                                config.sequence_length, config.truncation_bootstrap) if gru
                 else training_batch(state.params, traj, last_critic_in, hyper,
                                     config.truncation_bootstrap))
        learning_rate = hyper.learning_rate * (1.0 - index / num_updates if config.anneal_lr
                                               else 1.0)
        one_epoch = functools.partial(epoch, optimizer(hyper, learning_rate), hyper, forward,
                                      batch, config.num_minibatches)
        (params, opt_state), infos = jax.lax.scan(
            one_epoch, (state.params, state.opt_state),
            jax.random.split(k_epochs, config.update_epochs))
        episode_return, episode_length = mean_finished(
            traj["finished_return"], traj["finished_length"], traj["done"])
        metrics = {**jax.tree.map(jnp.mean, infos),
                   "episode_return": episode_return, "episode_length": episode_length,
                   "reward_scale": normalizer.scale, "learning_rate": learning_rate,
                   **maybe_evaluate(periodic_eval, actor_params(config, params), index,
                                    config.eval_every, num_updates - 1)}
        state = state.replace(params=params, opt_state=opt_state, env_state=env_state, obs=obs,
                              normalizer=normalizer, episodes=episodes, key=key, memory=memory,
                              episode_start=episode_start)
        return state, metrics

    return Trainer(init=init, update=update,
                   policy_params=lambda s: actor_params(config, s.params),
                   policy=policy, num_iterations=num_updates,
                   env_steps_per_iteration=config.batch_size, env_steps_init=0,
                   default_hyper=config.hyper)


def make_train(config: PPOConfig, env_params: EnvParams):
    """``train(key, hyper=None) -> {"policy_params", "metrics", "eval_untrained"}``."""
    return train_from(make_trainer(config, env_params))


AVP_CLIPS = (0.45, 0.45, 0.1)  # the paper's AVP reward clips for PPO (c_phi, c_theta, c_delta)

PAPER_VARIANTS = registry.paper_variants("caps_lambda", AVP_CLIPS)
# Ours: each paper variant with a memory, named "hist", "hist-caps", "gru-avp", ...
MEMORY_VARIANTS = registry.memory_variants(PAPER_VARIANTS, {"hist": "history", "gru": "gru"})

registry.register(registry.Algorithm(
    name="ppo", config_type=PPOConfig, make_trainer=make_trainer, policy=policy_for,
    variants={**PAPER_VARIANTS, **MEMORY_VARIANTS}, table_variants=tuple(PAPER_VARIANTS),
    wind_variant="caps", description="PPO as the paper's CleanRL code ran it"))
