"""Analytic policy gradients through the simulator (ours, beyond the paper), SHAC-style.

The paper's agents learn from sampled rewards only. x8jax's env is differentiable, so a policy
can follow the exact gradient of the task's return through the flight (Xu et al. 2022, SHAC):
each iteration flies ``num_envs`` environments for a window of ``horizon`` steps with the
deterministic policy and descends

    L(theta) = -1 / (N H) sum_envs [ sum_t gamma^t r_t + gamma^H V(s_H) ]

by backpropagation through the window (`jax.grad` of a `lax.scan` over `AttitudeEnv.step_env`
with the auto-reset of `AttitudeEnv.step`, its fresh episodes drawn outside the gradient); the
learned value V closes the truncated horizon. The critic is then
fitted to TD(lambda) targets of the window's (detached) rewards, and the environments carry on
from where the window ended. Gradients are clipped by global norm; non-finite ones (an airframe
that left its bounds mid-window) are zeroed rather than applied.

The policy is PPO's actor network (the same 64-64 tanh MLP and orthogonal init), with two
changes a gradient needs: the action is squashed by tanh rather than clipped (a clipped action
passes no gradient once it saturates), and the observation is centred and scaled by the fixed
`x8jax.task.obs_transforms.scale_obs` (the airspeed, about 60 km/h, would otherwise saturate the first layer).
The critic's head starts at gain 0.01, so the bootstrap starts near zero rather than at a
random function whose gradient would steer the first windows. Presets are ours (``fast``,
``quick``, ``tiny``; ``paper`` is the experiments' name for the full budget and takes
``fast``'s settings, as no paper trains this agent).
"""

from __future__ import annotations

import dataclasses
import math

import chex
import jax
import jax.numpy as jnp
import optax
from flax import struct

from x8jax.agents import registry
from x8jax.agents.config import PresetConfig, check_positive
from x8jax.agents.networks import init_mlp, mlp
from x8jax.agents.trainer import (EpisodeStats, Trainer, adam, finite_obs, make_periodic_eval,
                                  maybe_evaluate, mean_finished, model_hyper, reset_envs,
                                  train_from)
from x8jax.task.env import ACTION_SIZE, OBS_SIZE, AttitudeEnv, EnvParams
from x8jax.task.obs_transforms import scale_obs
from x8jax.task.policies import Policy, no_state

@struct.dataclass
class APGHyper:
    """Hyperparameters that may differ between models trained in one program (vmappable)."""

    actor_learning_rate: float = 3e-3  # Adam, linearly annealed to 0
    critic_learning_rate: float = 1e-3
    gamma: float = 0.99
    td_lambda: float = 0.95
    max_grad_norm: float = 1.0


# 192 windows of 64 envs x 64 steps, about PPO's 750k steps; nominal RMSE 0.0478 over the
# paper's five seeds, below PPO's 0.0515 from 459k steps on (docs/differentiable.md).
FAST = {"num_envs": 64, "horizon": 64, "total_timesteps": 786_432, "eval_every": 4}


@dataclasses.dataclass(frozen=True)
class APGConfig(PresetConfig):
    """Sizes and schedule (static); see `PRESETS` (all ours)."""

    num_envs: int = 64
    horizon: int = 64  # steps per differentiated window
    total_timesteps: int = 786_432  # iterations = total // (num_envs * horizon)
    critic_updates: int = 4  # full-batch critic steps per iteration
    hidden: tuple = (64, 64)  # PPO's actor
    critic_hidden: tuple = (64, 64)
    anneal_lr: bool = True
    eval_every: int = 4
    eval_targets: int = 4
    eval_steps: int = 1000
    hyper: APGHyper = APGHyper()

    PRESETS = {
        "fast": FAST,
        "paper": FAST,  # the experiments' full-budget preset name; there is no paper APG
        "quick": {"num_envs": 32, "horizon": 64, "total_timesteps": 65_536, "eval_steps": 500},
        # Seconds after compiling: tests and smoke runs.
        "tiny": {"num_envs": 16, "horizon": 32, "total_timesteps": 16 * 32 * 32,
                 "critic_updates": 2, "eval_every": 8, "eval_targets": 1, "eval_steps": 200},
    }

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.horizon

    @property
    def num_iterations(self) -> int:
        return self.total_timesteps // self.batch_size

    def validate(self) -> None:
        check_positive(self, "num_envs", "horizon", "total_timesteps", "critic_updates",
                       "eval_every", "eval_targets", "eval_steps")
        if self.num_iterations < 1:
            raise ValueError(f"total_timesteps = {self.total_timesteps} is below one window of "
                             f"num_envs * horizon = {self.batch_size} steps")


@struct.dataclass
class APGState:
    params: dict  # {"actor": mlp, "critic": mlp}
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    env_state: object
    obs: jnp.ndarray  # (num_envs, 14)
    episodes: EpisodeStats
    key: jnp.ndarray
    hyper: APGHyper


def init_params(key, config: APGConfig) -> dict:
    """PPO's actor initialisation (orthogonal, gain sqrt 2, head 0.01); the critic's alike."""
    k_actor, k_critic = jax.random.split(key)
    gains = (math.sqrt(2.0),) * len(config.hidden)
    return {"actor": init_mlp(k_actor, (OBS_SIZE,) + tuple(config.hidden) + (ACTION_SIZE,),
                              "orthogonal", gains + (0.01,)),
            "critic": init_mlp(k_critic, (OBS_SIZE,) + tuple(config.critic_hidden) + (1,),
                               "orthogonal", (math.sqrt(2.0),) * len(config.critic_hidden)
                               + (0.01,))}


def apg_act(actor, policy_state, obs, key):
    """The deterministic action tanh(MLP(scaled obs))."""
    del key
    chex.assert_axis_dimension(obs, -1, OBS_SIZE,
                               custom_message=f"APG acts on {OBS_SIZE}-value observations")
    return jnp.tanh(mlp(actor, scale_obs(obs), "tanh")), policy_state


POLICY = Policy(init=no_state, act=apg_act)


def value(critic, obs):
    return mlp(critic, scale_obs(obs), "tanh")[..., 0]


def optimizer(learning_rate, max_grad_norm):
    """Adam (eps 1e-8) after global-norm clipping; non-finite gradients become zero."""
    return optax.chain(optax.zero_nans(), adam(learning_rate, 1e-8, max_grad_norm))


def window_resets(env: AttitudeEnv, env_params: EnvParams, config: APGConfig, key):
    """(H, N) fresh episodes for the window's auto-resets, drawn outside the differentiated
    program (reverse mode cannot pass through the reset's sampling, which nothing learned
    feeds)."""
    keys = jax.random.split(key, (config.horizon, config.num_envs))
    return jax.vmap(jax.vmap(env.reset, in_axes=(0, None)), in_axes=(0, None))(keys, env_params)


def fly_window(env: AttitudeEnv, env_params: EnvParams, config: APGConfig, actor, env_state,
               obs, resets, key):
    """``horizon`` steps of every environment with the deterministic policy, differentiable
    in ``actor``; a finished episode is replaced by the step's episode of ``resets`` as
    `AttitudeEnv.step` does. Returns the final (env state, obs) and the (H, N) observations,
    rewards, dones and final observations."""
    step_envs = jax.vmap(env.step_env, in_axes=(0, 0, 0, None))

    def one_step(carry, xs):
        env_state, obs = carry
        step_key, (reset_obs, reset_state) = xs
        action = POLICY.act(actor, (), obs, None)[0]
        next_obs, next_state, reward, terminated, truncated, _ = step_envs(
            jax.random.split(step_key, config.num_envs), env_state, action, env_params)
        done = terminated | truncated
        env_state = jax.tree.map(
            lambda r, s: jnp.where(done.reshape(done.shape + (1,) * (s.ndim - 1)), r, s),
            reset_state, next_state)
        record = {"obs": obs, "reward": reward, "done": done, "final_obs": next_obs}
        return (env_state, jnp.where(done[:, None], reset_obs, next_obs)), record

    return jax.lax.scan(one_step, (env_state, obs),
                        (jax.random.split(key, config.horizon), resets))


def window_return(traj: dict, last_value, gamma):
    """Per environment sum_t gamma^t r_t + gamma^H V(s_H), each episode that ends in the window
    closing its own sum with the value of its final observation (`traj["final_value"]`)."""
    def backward(following, x):
        reward, done, final_value = x
        ret = reward + gamma * jnp.where(done, final_value, following)
        return ret, ret

    first, _ = jax.lax.scan(backward, last_value,
                            (traj["reward"], traj["done"], traj["final_value"]), reverse=True)
    return first


def actor_loss(actor, critic, env: AttitudeEnv, env_params: EnvParams, config: APGConfig,
               env_state, obs, resets, key, gamma):
    """-(window return) / horizon, averaged over environments; aux: the detached window."""
    (env_state, last_obs), traj = fly_window(env, env_params, config, actor, env_state, obs,
                                             resets, key)
    traj = {**traj, "final_value": value(critic, finite_obs(traj["final_obs"]))}
    ret = window_return(traj, value(critic, finite_obs(last_obs)), gamma)
    return -ret.mean() / config.horizon, (env_state, last_obs, traj)


def lambda_targets(traj: dict, last_value, gamma, td_lambda):
    """TD(lambda) value targets of a (H, N) window; an ended episode bootstraps from its final
    observation's value and does not carry the trace across the reset."""
    def backward(carry, x):
        following_target, following_value = carry
        reward, done, final_value, next_value = x
        bootstrap = jnp.where(done, final_value, (1 - td_lambda) * next_value
                              + td_lambda * following_target)
        target = reward + gamma * bootstrap
        return (target, next_value), target

    next_values = jnp.concatenate([traj["value"][1:], last_value[None]])
    _, targets = jax.lax.scan(backward, (last_value, last_value),
                              (traj["reward"], traj["done"], traj["final_value"], next_values),
                              reverse=True)
    return targets


def make_trainer(config: APGConfig, env_params: EnvParams, env: AttitudeEnv = AttitudeEnv()):
    """APG as a `Trainer`: each iteration one differentiated window, an actor step and
    ``critic_updates`` critic steps."""
    config.validate()
    num_iterations = config.num_iterations
    periodic_eval = make_periodic_eval(POLICY, env_params, config.eval_targets, config.eval_steps)

    def init(key, hyper: APGHyper):
        hyper = model_hyper(key, hyper)
        k_params, k_env, k_state = jax.random.split(key, 3)
        params = init_params(k_params, config)
        obs, env_state = reset_envs(env, env_params, k_env, config.num_envs)
        state = APGState(
            params=params,
            actor_opt=optimizer(hyper.actor_learning_rate,
                                hyper.max_grad_norm).init(params["actor"]),
            critic_opt=optimizer(hyper.critic_learning_rate,
                                 hyper.max_grad_norm).init(params["critic"]),
            env_state=env_state, obs=obs, episodes=EpisodeStats.create(config.num_envs),
            key=k_state, hyper=hyper)
        return state, periodic_eval(params["actor"])

    def critic_step(hyper, learning_rate, batch, carry, _):
        critic, opt_state = carry
        loss = lambda c: 0.5 * jnp.mean((value(c, batch["obs"]) - batch["target"]) ** 2)
        loss_value, grads = jax.value_and_grad(loss)(critic)
        updates, opt_state = optimizer(learning_rate, hyper.max_grad_norm).update(
            grads, opt_state, critic)
        return (optax.apply_updates(critic, updates), opt_state), loss_value

    def update(state: APGState, index):
        hyper, params = state.hyper, state.params
        key, k_window, k_resets = jax.random.split(state.key, 3)
        anneal = 1.0 - index / num_iterations if config.anneal_lr else 1.0
        resets = window_resets(env, env_params, config, k_resets)
        (loss, (env_state, obs, traj)), grads = jax.value_and_grad(actor_loss, has_aux=True)(
            params["actor"], params["critic"], env, env_params, config, state.env_state,
            state.obs, resets, k_window, hyper.gamma)
        grad_norm = optax.tree.norm(grads)
        actor_tx = optimizer(hyper.actor_learning_rate * anneal, hyper.max_grad_norm)
        updates, actor_opt = actor_tx.update(grads, state.actor_opt, params["actor"])
        actor = optax.apply_updates(params["actor"], updates)

        env_state, obs, traj = jax.lax.stop_gradient((env_state, obs, traj))
        traj = {**traj, "value": value(params["critic"], finite_obs(traj["obs"]))}
        targets = lambda_targets(traj, value(params["critic"], finite_obs(obs)), hyper.gamma,
                                 hyper.td_lambda)
        batch = {"obs": finite_obs(traj["obs"]).reshape(-1, OBS_SIZE),
                 "target": targets.reshape(-1)}
        step = lambda carry, x: critic_step(hyper, hyper.critic_learning_rate * anneal, batch,
                                            carry, x)
        (critic, critic_opt), critic_losses = jax.lax.scan(
            step, (params["critic"], state.critic_opt), None, length=config.critic_updates)

        def count(episodes, x):
            episodes, ret, length = episodes.step(*x)
            return episodes, (ret, length)

        episodes, (returns, lengths) = jax.lax.scan(count, state.episodes,
                                                    (traj["reward"], traj["done"]))
        episode_return, episode_length = mean_finished(returns, lengths, traj["done"])
        params = {"actor": actor, "critic": critic}
        metrics = {"actor_loss": loss, "critic_loss": critic_losses[-1], "grad_norm": grad_norm,
                   "grad_finite": jnp.isfinite(grad_norm).astype(loss.dtype),
                   "window_reward": traj["reward"].mean(), "episode_return": episode_return,
                   "episode_length": episode_length,
                   **maybe_evaluate(periodic_eval, actor, index, config.eval_every,
                                    num_iterations - 1)}
        state = state.replace(params=params, actor_opt=actor_opt, critic_opt=critic_opt,
                              env_state=env_state, obs=obs, episodes=episodes, key=key)
        return state, metrics

    return Trainer(init=init, update=update, policy_params=lambda s: s.params["actor"],
                   policy=POLICY, num_iterations=num_iterations,
                   env_steps_per_iteration=config.batch_size, env_steps_init=0,
                   default_hyper=config.hyper)


def make_train(config: APGConfig, env_params: EnvParams):
    """``train(key, hyper=None) -> {"policy_params", "metrics", "eval_untrained"}``."""
    return train_from(make_trainer(config, env_params))


registry.register(registry.Algorithm(
    name="apg", config_type=APGConfig, make_trainer=make_trainer, policy=lambda config: POLICY,
    in_paper=False,
    description="ours, beyond the paper: analytic policy gradients through the simulator "
                "(SHAC-style windows with a learned value)"))
