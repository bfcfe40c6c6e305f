"""SAC as the paper ran it (CleanRL's continuous SAC), with CAPS as an option, in one program.

After ``learning_starts`` uniformly random steps, every environment step is followed by one
twin-Q update (batch from the replay buffer, the step's transition included), every
``policy_frequency``-th step by that many actor (and entropy-temperature) updates on the same
batch, and by a Polyak update of the target Qs (``tau``) each step. The actor is a ReLU MLP
giving mean and log-std (``log_std = -5 + 3.5 (tanh(x) + 1)``); actions are ``tanh`` of a
Gaussian sample with the log-prob corrected for the squashing. Rewards are normalised as gymnasium's ``NormalizeReward``
before they are stored. Truncation bootstraps: the buffer stores the episode's real last
observation as ``next_obs`` and only termination zeroes the next value. CAPS adds
``caps_lambda * mean((tanh(mu(s_t)) - tanh(mu(s_t+1)))^2)`` to the actor loss, with
``s_t+1 = s_t`` where the episode ended. AVP is a reward setting of the environment.

Opt-in settings of ours (off in ``paper``; the ``fast`` preset uses them, docs/sac.md):
``num_envs`` environments per vector step, ``updates_per_step`` updates after each,
LayerNorm critics (``critic_layer_norm``), n-step targets (``n_step``, `n_step_transition`),
the observation centred and scaled (``obs_scaling``, `x8jax.task.obs_transforms.scale_obs`: the agent, its
buffer and its evaluation policy see only scaled observations) and half of each batch mirrored
left-right (``mirror_augment``, `mirror_half`).

One iteration is a block of ``steps_per_iteration`` environment steps with their updates;
``make_train(config, env_params) -> train(key, hyper=None)``, vmappable over keys and `SACHyper`.

Layout: the networks (`actor_outputs`, `sample_action`, `q_values`), the pure losses (`q_loss`,
`actor_loss` with CAPS, `temperature_loss`), the update steps on a `SACState` (`update_q`,
`update_policy`, `update_targets`), the environment step (`env_step`), and `make_trainer`
tying them into the training loop.
"""

from __future__ import annotations

import dataclasses
import functools

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from x8jax.agents import registry
from x8jax.agents.config import PresetConfig, check_positive
from x8jax.agents.networks import init_mlp, mlp, normal_log_prob
from x8jax.agents.normalization import RewardNormalizer
from x8jax.agents.replay import ReplayBuffer
from x8jax.agents.trainer import (EpisodeStats, Trainer, adam, finite_obs, make_periodic_eval,
                                  maybe_evaluate, mean_finished, model_hyper, reset_envs,
                                  train_from)
from x8jax.task.env import ACTION_SIZE, OBS_SIZE, AttitudeEnv, EnvParams
from x8jax.task.obs_transforms import mirror_action, mirror_obs, scale_obs
from x8jax.task.policies import Policy, no_state

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@struct.dataclass
class SACHyper:
    """Hyperparameters that may differ between models trained in one program (vmappable)."""

    policy_lr: float = 3e-4
    q_lr: float = 1e-3
    alpha_lr: float = 1e-3  # CleanRL uses the Q learning rate for the temperature
    caps_lambda: float = 0.0  # CAPS temporal weight; the paper's CAPS variant uses 0.05
    gamma: float = 0.99  # also the reward normaliser's discount
    tau: float = 0.005
    target_entropy: float = -2.0  # -action_size
    initial_alpha: float = 1.0  # CleanRL's autotune starts from log alpha = 0


@dataclasses.dataclass(frozen=True)
class SACConfig(PresetConfig):
    """Sizes and switches (static). Defaults are the paper's; see `PRESETS`."""

    num_envs: int = 1
    total_timesteps: int = 750_000  # per model, random steps included
    learning_starts: int = 5_000  # uniformly random steps before any update
    buffer_size: int = 1_000_000
    batch_size: int = 256
    policy_frequency: int = 2
    hidden: tuple = (256, 256)
    autotune: bool = True  # False: alpha stays at initial_alpha
    normalize_reward: bool = True
    return_reset_on_truncation: bool = False  # see x8jax.agents.normalization
    steps_per_iteration: int = 1000  # environment steps (per env) per iteration
    # Ours, not the paper's (off by default): the settings of massively parallel off-policy
    # training (many environments per update, see `PRESETS["fast"]` and docs/sac.md).
    updates_per_step: int = 1  # gradient updates (Q, and the delayed policy) per vector step
    critic_layer_norm: bool = False  # LayerNorm in the twin Qs' hidden layers
    n_step: int = 1  # n-step TD targets (1: the paper's one-step target)
    obs_scaling: bool = False  # the airspeed centred and scaled (x8jax.task.obs_transforms.scale_obs)
    mirror_augment: bool = False  # half of each batch mirrored left-right (`mirror_half`)
    eval_every: int = 50  # iterations between periodic evaluations (and after the last)
    eval_targets: int = 4  # per reference set (easy, medium)
    eval_steps: int = 1000
    hyper: SACHyper = SACHyper()

    PRESETS = {
        "paper": {},
        # Ours (docs/sac.md, row L): the paper's 750k steps per seed from 2 environments stepped
        # together, 2 updates per vector step (the paper's one update per env step) of 32-32
        # networks on batches of 64, LayerNorm critics, 20-step targets (0.2 s at 100 Hz) and
        # half of each batch mirrored left-right. The quickest setting measured on a 2-core CPU
        # at the paper's SAC quality (5 seeds on two CPU devices: nominal 0.0481 +- 0.0019, the
        # paper's 0.0664; hard 0.1096 +- 0.0098 against 0.1115; 3-step targets gave 0.143).
        # The buffer holds the whole budget (749,120 steps), as the paper's 1M does, so it never
        # wraps and trains the same bits; a quarter less to hold and to save.
        "fast": {"num_envs": 2, "updates_per_step": 2, "hidden": (32, 32), "batch_size": 64,
                 "critic_layer_norm": True, "n_step": 20, "mirror_augment": True,
                 "learning_starts": 5120, "steps_per_iteration": 500, "buffer_size": 750_000},
        # Minutes on a 2-core CPU: the paper's schedule (one update per step) on a small
        # budget with smaller networks and batches.
        "quick": {"total_timesteps": 40_000, "learning_starts": 2_000, "buffer_size": 40_000,
                  "hidden": (64, 64), "batch_size": 128, "steps_per_iteration": 1000,
                  "eval_every": 10, "eval_steps": 500},
        # Seconds: smoke runs of the whole pipeline (tests); the policy barely moves.
        "tiny": {"total_timesteps": 1_200, "learning_starts": 200, "buffer_size": 1_200,
                 "hidden": (32, 32), "batch_size": 32, "steps_per_iteration": 100,
                 "eval_every": 5, "eval_targets": 1, "eval_steps": 200},
    }

    @property
    def random_steps(self) -> int:
        """Vector steps of uniformly random actions."""
        return self.learning_starts // self.num_envs

    @property
    def num_iterations(self) -> int:
        return (self.total_timesteps - self.learning_starts) // (
            self.num_envs * self.steps_per_iteration)

    def validate(self) -> None:
        check_positive(self, "num_envs", "total_timesteps", "learning_starts", "buffer_size",
                       "batch_size", "policy_frequency", "steps_per_iteration", "eval_every",
                       "eval_targets", "eval_steps", "updates_per_step", "n_step")
        if (self.steps_per_iteration * self.updates_per_step) % self.policy_frequency:
            raise ValueError(f"steps_per_iteration x updates_per_step = "
                             f"{self.steps_per_iteration} x {self.updates_per_step} must be a "
                             f"multiple of policy_frequency = {self.policy_frequency}")
        if self.mirror_augment and self.batch_size % 2:
            raise ValueError(f"mirror_augment mirrors half of each batch: batch_size = "
                             f"{self.batch_size} must be even")
        if self.random_steps < 1:
            raise ValueError(f"learning_starts = {self.learning_starts} gives no random step "
                             f"with num_envs = {self.num_envs}")
        if self.random_steps < self.n_step:
            raise ValueError(f"learning_starts = {self.learning_starts} gives fewer random "
                             f"vector steps than n_step = {self.n_step} with num_envs = "
                             f"{self.num_envs}")
        if self.num_iterations < 1:
            raise ValueError(f"total_timesteps = {self.total_timesteps} leaves no iteration of "
                             f"{self.num_envs} x {self.steps_per_iteration} steps after "
                             f"learning_starts = {self.learning_starts}")


@struct.dataclass
class SACState:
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


def optimizers(hyper: SACHyper) -> dict:
    """Adam for the actor, the twin Qs and the log temperature, each at its own rate."""
    return {"actor": adam(hyper.policy_lr, 1e-8), "q": adam(hyper.q_lr, 1e-8),
            "alpha": adam(hyper.alpha_lr, 1e-8)}


def q_loss(q_params, params, log_alpha, batch, hyper: SACHyper, key, layer_norm: bool = False):
    """Both heads' mean squared errors to the soft TD target, summed; aux: the mean Q.

    The target, ``r + gamma (1 - terminated) (min target Q - alpha log pi)`` at a fresh next
    action, carries no gradient. n-step transitions (`n_step_transition`) bring their own return,
    bootstrap observation and ``gamma^m``."""
    bootstrap_obs = batch.get("bootstrap_obs", batch["next_obs"])
    discount = batch.get("gamma_n", hyper.gamma)
    next_action, next_log_prob = sample_action(params["actor"], bootstrap_obs, key)
    next_q = q_values(params["q_target"], bootstrap_obs, next_action, layer_norm).min(axis=0)
    next_q = next_q - jnp.exp(log_alpha) * next_log_prob
    not_terminal = 1.0 - batch["terminated"].astype(next_q.dtype)
    target = jax.lax.stop_gradient(batch["reward"] + discount * not_terminal * next_q)
    q = q_values(q_params, batch["obs"], batch["action"], layer_norm)
    return jnp.sum(jnp.mean((q - target) ** 2, axis=-1)), q.mean()


def actor_loss(actor_params, q_params, log_alpha, batch, hyper: SACHyper, key,
               layer_norm: bool = False):
    """``mean(alpha log pi - min Q)`` at a fresh action plus CAPS's temporal term; aux: that
    term. CAPS's next state is the state itself where the episode ended."""
    action, log_prob = sample_action(actor_params, batch["obs"], key)
    q = q_values(q_params, batch["obs"], action, layer_norm).min(axis=0)
    caps_next = jnp.where(batch["ended"][:, None], batch["obs"], batch["next_obs"])
    caps = jnp.mean((deterministic_action(actor_params, batch["obs"])
                     - deterministic_action(actor_params, caps_next)) ** 2)
    return jnp.mean(jnp.exp(log_alpha) * log_prob - q) + hyper.caps_lambda * caps, caps


def temperature_loss(log_alpha, actor_params, batch, hyper: SACHyper, key):
    """CleanRL's autotune loss ``mean(-alpha (log pi + target entropy))``, log pi held fixed."""
    _, log_prob = sample_action(actor_params, batch["obs"], key)
    entropy_gap = jax.lax.stop_gradient(log_prob + hyper.target_entropy)
    return jnp.mean(-jnp.exp(log_alpha) * entropy_gap)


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
    """One step of the twin Qs on `q_loss`."""
    (loss, q_mean), grads = jax.value_and_grad(q_loss, has_aux=True)(
        s.params["q"], s.params, s.log_alpha, batch, s.hyper, key, layer_norm)
    return apply_gradients(s, "q", grads), {"q_loss": loss, "q_mean": q_mean}


def update_actor(s: SACState, batch, key, layer_norm: bool = False):
    """One step of the actor on `actor_loss`."""
    (loss, caps), grads = jax.value_and_grad(actor_loss, has_aux=True)(
        s.params["actor"], s.params["q"], s.log_alpha, batch, s.hyper, key, layer_norm)
    return apply_gradients(s, "actor", grads), {"actor_loss": loss, "caps_loss": caps}


def update_temperature(s: SACState, batch, key) -> SACState:
    """One step of log alpha on `temperature_loss`, with the actor just updated."""
    grads = jax.grad(temperature_loss)(s.log_alpha, s.params["actor"], batch, s.hyper, key)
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
    (`x8jax.task.obs_transforms.mirror_obs`, `mirror_action`; rewards and flags stay): every transition's mirror
    is a transition of the same task, so the learner sees both sides of each flight. The samples
    are drawn independently, so the second half is as good as a random half."""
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
        action, _ = sample_action(s.params["actor"], s.obs, k_act)
    next_obs, env_state, reward, terminated, truncated, info = jax.vmap(
        env.step, in_axes=(0, 0, 0, None))(
        jax.random.split(k_env, config.num_envs), s.env_state, action, env_params)
    next_obs, final_obs = agent_obs(config, next_obs), agent_obs(config, info["final_obs"])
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
    params = init_params(k_params, config)
    log_alpha = jnp.log(hyper.initial_alpha)
    opts = optimizers(hyper)
    obs, env_state = reset_envs(env, env_params, k_env, config.num_envs)
    obs = agent_obs(config, obs)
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
    policy = policy_for(config)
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


AVP_CLIPS = (0.25, 0.25, 0.5)  # the paper's AVP reward clips for SAC (c_phi, c_theta, c_delta)

registry.register(registry.Algorithm(
    name="sac", config_type=SACConfig, make_trainer=make_trainer,
    policy=policy_for, variants=registry.paper_variants("caps_lambda", AVP_CLIPS),
    wind_variant="caps", description="SAC as the paper's CleanRL code ran it"))
