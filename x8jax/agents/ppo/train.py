"""PPO's training loop as a `x8jax.agents.trainer.Trainer`: each iteration a rollout of
``num_steps`` steps in ``num_envs`` environments, GAE, then ``update_epochs`` epochs of
``num_minibatches`` shuffled minibatch steps on `losses.ppo_loss`. The memory kind's strategy
(`x8jax.agents.ppo.memory`) supplies everything that differs between kinds."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optax
from flax import struct

from x8jax.agents.networks import normal_log_prob
from x8jax.agents.normalization import RewardNormalizer
from x8jax.agents.ppo.config import PPOConfig, PPOHyper
from x8jax.agents.ppo.losses import ppo_loss
from x8jax.agents.ppo.memory import memory_for
from x8jax.agents.ppo.networks import actor_distribution, value
from x8jax.agents.trainer import (EpisodeStats, Trainer, adam, finite_obs, make_periodic_eval,
                                  maybe_evaluate, mean_finished, model_hyper, reset_envs,
                                  train_from)
from x8jax.task.env import AttitudeEnv, EnvParams


@struct.dataclass
class PPOState:
    params: dict  # {"actor": mlp, "log_std": (2,), "critic": mlp}, GRUs for memory="gru"
    opt_state: optax.OptState
    env_state: object
    obs: jnp.ndarray  # (num_envs, 14)
    normalizer: RewardNormalizer
    episodes: EpisodeStats
    key: jnp.ndarray
    hyper: PPOHyper
    # Memory per environment (the strategy's ``initial``; () for the plain MLP) and whether its
    # next step starts an episode.
    memory: object = ()
    episode_start: object = ()


def optimizer(hyper: PPOHyper, learning_rate):
    """Adam (eps 1e-5) after global-norm gradient clipping, at ``learning_rate``."""
    return adam(learning_rate, 1e-5, hyper.max_grad_norm)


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
    trajectory: what the strategy's ``record`` keeps, and ``final_obs``, the critic's inputs for
    each step's next observation in the same episode."""
    params, hyper = state.params, state.hyper
    memory_kind = memory_for(config)
    step_envs = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def one_step(carry, step_key):
        env_state, obs, normalizer, episodes, memory_in, start = carry
        k_act, k_env = jax.random.split(step_key)
        memory, actor_in, critic_in = memory_kind.read(params, memory_in, obs, start)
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
        record = {**memory_kind.record(obs, actor_in, memory_in, start), "action": action,
                  "log_prob": normal_log_prob(action, mean, log_std),
                  "value": value(params, critic_in), "reward": train_reward,
                  "terminated": terminated, "done": done,
                  "final_obs": memory_kind.read(params, memory, final_obs,
                                                jnp.zeros_like(done))[2],
                  "finished_return": finished_return, "finished_length": finished_length}
        next_carry = (env_state, next_obs, normalizer, episodes, memory,
                      memory_kind.next_start(done))
        return next_carry, record

    carry = (state.env_state, state.obs, state.normalizer, state.episodes, state.memory,
             state.episode_start)
    return jax.lax.scan(one_step, carry, jax.random.split(key, config.num_steps))


def make_trainer(config: PPOConfig, env_params: EnvParams, env: AttitudeEnv = AttitudeEnv()):
    """PPO as a `Trainer`: each iteration a rollout, GAE and the epochs of minibatch steps."""
    config.validate()
    num_updates = config.num_updates
    memory_kind = memory_for(config)
    periodic_eval = make_periodic_eval(memory_kind.policy, env_params, config.eval_targets,
                                       config.eval_steps)

    def init(key, hyper: PPOHyper):
        hyper = model_hyper(key, hyper)
        k_params, k_env, k_state = jax.random.split(key, 3)
        params = memory_kind.init_params(k_params, config.hidden)
        obs, env_state = reset_envs(env, env_params, k_env, config.num_envs)
        memory, episode_start = memory_kind.initial(config.num_envs)
        state = PPOState(params=params,
                         opt_state=optimizer(hyper, hyper.learning_rate).init(params),
                         env_state=env_state, obs=obs,
                         normalizer=RewardNormalizer.create(config.num_envs),
                         episodes=EpisodeStats.create(config.num_envs), key=k_state, hyper=hyper,
                         memory=memory, episode_start=episode_start)
        return state, periodic_eval(memory_kind.actor_params(params))

    def update(state: PPOState, index):
        hyper = state.hyper
        key, k_rollout, k_epochs = jax.random.split(state.key, 3)
        (env_state, obs, normalizer, episodes, memory, episode_start), traj = rollout(
            env, env_params, config, state, k_rollout)
        last_critic_in = memory_kind.read(state.params, memory, obs, episode_start)[2]
        batch = memory_kind.batch(state.params, traj, last_critic_in, hyper,
                                  config.truncation_bootstrap)
        learning_rate = hyper.learning_rate * (1.0 - index / num_updates if config.anneal_lr
                                               else 1.0)
        one_epoch = functools.partial(epoch, optimizer(hyper, learning_rate), hyper,
                                      memory_kind.forward, batch, config.num_minibatches)
        (params, opt_state), infos = jax.lax.scan(
            one_epoch, (state.params, state.opt_state),
            jax.random.split(k_epochs, config.update_epochs))
        episode_return, episode_length = mean_finished(
            traj["finished_return"], traj["finished_length"], traj["done"])
        metrics = {**jax.tree.map(jnp.mean, infos),
                   "episode_return": episode_return, "episode_length": episode_length,
                   "reward_scale": normalizer.scale, "learning_rate": learning_rate,
                   **maybe_evaluate(periodic_eval, memory_kind.actor_params(params), index,
                                    config.eval_every, num_updates - 1)}
        state = state.replace(params=params, opt_state=opt_state, env_state=env_state, obs=obs,
                              normalizer=normalizer, episodes=episodes, key=key, memory=memory,
                              episode_start=episode_start)
        return state, metrics

    return Trainer(init=init, update=update,
                   policy_params=lambda s: memory_kind.actor_params(s.params),
                   policy=memory_kind.policy, num_iterations=num_updates,
                   env_steps_per_iteration=config.batch_size, env_steps_init=0,
                   default_hyper=config.hyper)


def make_train(config: PPOConfig, env_params: EnvParams):
    """``train(key, hyper=None) -> {"policy_params", "metrics", "eval_untrained"}``."""
    return train_from(make_trainer(config, env_params))
