"""SAC training as a `x8jax.agents.trainer.Trainer`: environment to update in one compiled
program, vmappable over keys and `SACHyper`.

Schedule (CleanRL's): after ``learning_starts`` uniformly random steps, every environment step
is followed by one twin-Q update (batch from the replay buffer, the step's transition included),
every ``policy_frequency``-th step by that many actor (and entropy-temperature) updates on the
same batch, and by a Polyak update of the target Qs (``tau``) each step. Rewards are normalised
as gymnasium's ``NormalizeReward`` before they are stored. With ``num_envs`` > 1 each vector
step is followed by ``updates_per_step`` such updates (ours, docs/sac.md).

One iteration is a block of ``steps_per_iteration`` environment steps with their updates;
``make_train(config, env_params) -> train(key, hyper=None)``.

Layout: the state (`SACState`), the update steps on it (`update_q`, `update_policy`,
`update_targets`), the transitions stored and sampled (`n_step_transition`, `mirror_half`),
the environment step (`env_step`), and `make_trainer` tying them into the training loop.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optax
from flax import struct

from x8jax.agents.normalization import RewardNormalizer
from x8jax.agents.replay import ReplayBuffer
from x8jax.agents.sac import losses, networks
from x8jax.agents.sac.config import SACConfig, SACHyper
from x8jax.agents.trainer import (EpisodeStats, Trainer, adam, finite_obs, make_periodic_eval,
                                  maybe_evaluate, mean_finished, model_hyper, reset_envs,
                                  train_from)
from x8jax.task.env import ACTION_SIZE, AttitudeEnv, EnvParams
from x8jax.task.obs_transforms import mirror_action, mirror_obs


@struct.dataclass
class SACState:
    """Everything one model's training carries from step to step."""

    params: dict  # {"actor": mlp, "q": two stacked mlps, "q_target": the same}
    log_alpha: jnp.ndarray
    opt_states: dict  # actor, q, alpha
    env_state: object
    obs: jnp.ndarray  # (num_envs, 14)
    normalizer: RewardNormalizer
    episodes: EpisodeStats
    buffer: ReplayBuffer
    key: jnp.ndarray
    hyper: SACHyper
    window: dict | None = None  # n_step > 1: each env's last n one-step transitions, oldest first


def optimizers(hyper: SACHyper) -> dict:
    """Adam for the actor, the twin Qs and the log temperature, each at its own rate."""
    return {"actor": adam(hyper.policy_lr, 1e-8), "q": adam(hyper.q_lr, 1e-8),
            "alpha": adam(hyper.alpha_lr, 1e-8)}


def apply_gradients(s: SACState, name: str, grads) -> SACState:
    """``s`` after one Adam step of ``params[name]`` ("actor", "q") or of log alpha ("alpha")."""
    current = s.log_alpha if name == "alpha" else s.params[name]
    updates, opt_state = optimizers(s.hyper)[name].update(grads, s.opt_states[name])
    stepped = optax.apply_updates(current, updates)
    opt_states = {**s.opt_states, name: opt_state}
    if name == "alpha":
        return s.replace(log_alpha=stepped, opt_states=opt_states)
    return s.replace(params={**s.params, name: stepped}, opt_states=opt_states)


def update_q(s: SACState, batch, key, layer_norm: bool = False):
    """One step of the twin Qs on `losses.q_loss`."""
    (loss, q_mean), grads = jax.value_and_grad(losses.q_loss, has_aux=True)(
        s.params["q"], s.params, s.log_alpha, batch, s.hyper, key, layer_norm)
    return apply_gradients(s, "q", grads), {"q_loss": loss, "q_mean": q_mean}


def update_actor(s: SACState, batch, key, layer_norm: bool = False):
    """One step of the actor on `losses.actor_loss`."""
    (loss, caps), grads = jax.value_and_grad(losses.actor_loss, has_aux=True)(
        s.params["actor"], s.params["q"], s.log_alpha, batch, s.hyper, key, layer_norm)
    return apply_gradients(s, "actor", grads), {"actor_loss": loss, "caps_loss": caps}


def update_temperature(s: SACState, batch, key) -> SACState:
    """One step of log alpha on `losses.temperature_loss`, with the actor just updated."""
    grads = jax.grad(losses.temperature_loss)(s.log_alpha, s.params["actor"], batch, s.hyper, key)
    return apply_gradients(s, "alpha", grads)


def update_targets(s: SACState) -> SACState:
    """Polyak averaging of the target Qs towards the Qs (rate ``tau``)."""
    tau = s.hyper.tau
    q_target = jax.tree.map(lambda q, t: tau * q + (1.0 - tau) * t, s.params["q"],
                            s.params["q_target"])
    return s.replace(params={**s.params, "q_target": q_target})


def update_policy(s: SACState, batch, key, config: SACConfig):
    """CleanRL's delayed policy update: ``policy_frequency`` actor steps on one batch, each
    followed by a temperature step when ``autotune``; reports the last actor step."""
    for k in jax.random.split(key, config.policy_frequency):
        k_actor, k_alpha = jax.random.split(k)
        s, info = update_actor(s, batch, k_actor, config.critic_layer_norm)
        if config.autotune:
            s = update_temperature(s, batch, k_alpha)
    return s, info


def skip_policy_update(s: SACState, batch, key):
    """`update_policy`'s other branch: no step, NaN losses (left out of the iteration's mean)."""
    del batch, key
    nan = jnp.asarray(jnp.nan, s.log_alpha.dtype)
    return s, {"actor_loss": nan, "caps_loss": nan}


def mirror_half(batch: dict) -> dict:
    """The batch with its second half replaced by those transitions' mirror images
    (`x8jax.task.obs_transforms.mirror_obs`, `mirror_action`; rewards and flags stay): every
    transition's mirror is a transition of the same task, so the learner sees both sides of each
    flight. The samples are drawn independently, so the second half is as good as a random
    half."""
    half = batch["obs"].shape[0] // 2
    mirrors = {"obs": mirror_obs, "next_obs": mirror_obs, "bootstrap_obs": mirror_obs,
               "action": mirror_action}
    return {name: (value.at[half:].set(mirrors[name](value[half:])) if name in mirrors
                   else value) for name, value in batch.items()}


def n_step_transition(window: dict, gamma) -> dict:
    """The n-step transition starting at the oldest of ``window``'s one-step transitions
    (leaves (n, num_envs, ...)), cut at the first episode end: the discounted sum of the m <= n
    rewards, the observation to bootstrap from, ``gamma^m`` and whether the episode terminated.
    The one-step ``next_obs`` and ``ended`` stay (CAPS's next state)."""
    ended = window["ended"].astype(window["reward"].dtype)
    alive = jnp.cumprod(jnp.concatenate([jnp.ones_like(ended[:1]), 1.0 - ended[:-1]]), axis=0)
    steps = alive.sum(axis=0)  # m
    powers = gamma ** jnp.arange(ended.shape[0], dtype=ended.dtype)[:, None]
    last = jnp.asarray(steps, jnp.int32) - 1
    at_last = lambda x: jnp.take_along_axis(
        x, last.reshape((1, -1) + (1,) * (x.ndim - 2)), axis=0)[0]
    first = jax.tree.map(lambda x: x[0], window)
    return {**first, "reward": jnp.sum(alive * powers * window["reward"], axis=0),
            "terminated": at_last(window["terminated"]),
            "bootstrap_obs": at_last(window["next_obs"]), "gamma_n": gamma ** steps}


def env_step(env: AttitudeEnv, env_params: EnvParams, config: SACConfig, s: SACState, key,
             uniform: bool):
    """Act in every environment (uniformly at random, or sampling the actor) and step them.

    Returns the new state, the transitions to store (not stored yet: the buffer stores the
    episode's real last observation as ``next_obs``) and the finished-episode record. With
    ``n_step`` > 1 the transitions are the n-step ones that start ``n_step - 1`` steps earlier
    (so each transition is stored once, late; `make_trainer`'s init fills the first window)."""
    k_act, k_env = jax.random.split(key)
    if uniform:
        action = jax.random.uniform(k_act, (config.num_envs, ACTION_SIZE), s.obs.dtype, -1.0,
                                    1.0)
    else:
        action, _ = networks.sample_action(s.params["actor"], s.obs, k_act)
    next_obs, env_state, reward, terminated, truncated, info = jax.vmap(
        env.step, in_axes=(0, 0, 0, None))(
        jax.random.split(k_env, config.num_envs), s.env_state, action, env_params)
    next_obs = networks.agent_obs(config, next_obs)
    final_obs = networks.agent_obs(config, info["final_obs"])
    done = terminated | truncated
    normalizer, stored_reward = s.normalizer.step(
        reward, terminated, truncated, s.hyper.gamma, config.normalize_reward,
        config.return_reset_on_truncation)
    episodes, finished_return, finished_length = s.episodes.step(reward, done)
    transition = {
        "obs": s.obs, "action": action, "reward": stored_reward,
        "next_obs": jnp.where(done[:, None], finite_obs(final_obs), next_obs),
        "terminated": terminated, "ended": done}
    s = s.replace(env_state=env_state, obs=next_obs, normalizer=normalizer, episodes=episodes)
    if config.n_step > 1:
        window = jax.tree.map(lambda w, x: jnp.concatenate([w[1:], x[None]]), s.window,
                              transition)
        s, transition = s.replace(window=window), n_step_transition(window, s.hyper.gamma)
    return s, transition, {"finished_return": finished_return,
                           "finished_length": finished_length, "done": done}


def initial_state(config: SACConfig, env: AttitudeEnv, env_params: EnvParams, hyper: SACHyper,
                  k_params, k_env, k_state) -> SACState:
    """Fresh networks and optimizers, reset environments, an empty buffer."""
    dtype = jnp.zeros(()).dtype
    params = networks.init_params(k_params, config)
    log_alpha = jnp.log(hyper.initial_alpha)
    opts = optimizers(hyper)
    obs, env_state = reset_envs(env, env_params, k_env, config.num_envs)
    obs = networks.agent_obs(config, obs)
    example = {"obs": obs[0], "action": jnp.zeros((ACTION_SIZE,), dtype),
               "reward": jnp.zeros((), dtype), "next_obs": obs[0],
               "terminated": jnp.asarray(False), "ended": jnp.asarray(False)}
    window = None
    if config.n_step > 1:
        window = jax.tree.map(lambda x: jnp.zeros((config.n_step, config.num_envs) + x.shape,
                                                  x.dtype), example)
        example = {**example, "bootstrap_obs": obs[0], "gamma_n": jnp.zeros((), dtype)}
    return SACState(params=params, log_alpha=log_alpha,
                    opt_states={"actor": opts["actor"].init(params["actor"]),
                                "q": opts["q"].init(params["q"]),
                                "alpha": opts["alpha"].init(log_alpha)},
                    env_state=env_state, obs=obs,
                    normalizer=RewardNormalizer.create(config.num_envs),
                    episodes=EpisodeStats.create(config.num_envs),
                    buffer=ReplayBuffer.create(example, config.buffer_size), key=k_state,
                    hyper=hyper, window=window)


def make_trainer(config: SACConfig, env_params: EnvParams, env: AttitudeEnv = AttitudeEnv()):
    """SAC as a `Trainer`: ``init`` takes the uniformly random steps, each iteration
    ``steps_per_iteration`` steps with their updates."""
    config.validate()
    policy = networks.policy_for(config)
    periodic_eval = make_periodic_eval(policy, env_params, config.eval_targets, config.eval_steps)
    step = functools.partial(env_step, env, env_params, config)
    policy_update = functools.partial(update_policy, config=config)
    n_envs = config.num_envs

    def random_step(s: SACState, key):
        s, transition, _ = step(s, key, uniform=True)
        return s.replace(buffer=s.buffer.add(transition)), None

    def fill_window(s: SACState, key):
        """A random step whose transition only enters the n-step window."""
        return step(s, key, uniform=True)[0], None

    def gradient_update(s: SACState, pending, keys, update_index):
        """A Q update and a target update; on every ``policy_frequency``-th update the policy
        update too. ``keys``: the sample's, the Q update's and the policy update's.
        ``update_index`` counts the iteration's updates and is never batched, so the branch
        stays a branch under `vmap`."""
        k_sample, k_q, k_policy = keys
        batch = s.buffer.sample(k_sample, config.batch_size, pending)
        if config.mirror_augment:
            batch = mirror_half(batch)
        s, q_info = update_q(s, batch, k_q, config.critic_layer_norm)
        due = update_index % config.policy_frequency == config.policy_frequency - 1
        s, policy_info = jax.lax.cond(due, policy_update, skip_policy_update, s, batch, k_policy)
        return update_targets(s), {**q_info, **policy_info}

    def train_step(carry, xs):
        """One environment step, then ``updates_per_step`` gradient updates. New transitions
        wait in ``pending`` until the iteration ends (see `x8jax.agents.replay`)."""
        s, pending = carry
        key, step_index = xs
        n_updates = config.updates_per_step
        keys = jax.random.split(key, 1 + 3 * n_updates)
        s, transition, record = step(s, keys[0], uniform=False)
        pending = pending.add(transition)
        if n_updates == 1:
            s, info = gradient_update(s, pending, keys[1:], step_index)
        else:
            s, infos = jax.lax.scan(
                lambda s, xs: gradient_update(s, pending, *xs), s,
                (keys[1:].reshape((n_updates, 3) + keys.shape[1:]),
                 step_index * n_updates + jnp.arange(n_updates, dtype=jnp.int32)))
            info = jax.tree.map(jnp.nanmean, infos)
        return (s, pending), (record, info)

    def init(key, hyper: SACHyper):
        hyper = model_hyper(key, hyper)
        k_params, k_env, k_random, k_state = jax.random.split(key, 4)
        s = initial_state(config, env, env_params, hyper, k_params, k_env, k_state)
        untrained = periodic_eval(s.params["actor"])
        random_keys = jax.random.split(k_random, config.random_steps)
        if config.n_step > 1:
            s, _ = jax.lax.scan(fill_window, s, random_keys[:config.n_step - 1])
            random_keys = random_keys[config.n_step - 1:]
        s, _ = jax.lax.scan(random_step, s, random_keys)
        return s, untrained

    def update(s: SACState, index):
        key, k_block = jax.random.split(s.key)
        steps = config.steps_per_iteration
        (s, pending), (records, infos) = jax.lax.scan(
            train_step, (s.replace(key=key), s.buffer.pending(steps * n_envs)),
            (jax.random.split(k_block, steps), jnp.arange(steps, dtype=jnp.int32)))
        s = s.replace(buffer=s.buffer.flush(pending))
        episode_return, episode_length = mean_finished(
            records["finished_return"], records["finished_length"], records["done"])
        metrics = {**jax.tree.map(jnp.nanmean, infos), "alpha": jnp.exp(s.log_alpha),
                   "episode_return": episode_return, "episode_length": episode_length,
                   "reward_scale": s.normalizer.scale,
                   **maybe_evaluate(periodic_eval, s.params["actor"], index, config.eval_every,
                                    config.num_iterations - 1)}
        return s, metrics

    return Trainer(init=init, update=update, policy_params=lambda s: s.params["actor"],
                   policy=policy, num_iterations=config.num_iterations,
                   env_steps_per_iteration=n_envs * config.steps_per_iteration,
                   env_steps_init=n_envs * config.random_steps, default_hyper=config.hyper)


def make_train(config: SACConfig, env_params: EnvParams):
    """``train(key, hyper=None) -> {"policy_params", "metrics", "eval_untrained"}``."""
    return train_from(make_trainer(config, env_params))

