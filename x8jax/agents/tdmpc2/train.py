"""TD-MPC2 training as a `common.Trainer`: environment to update in one compiled program,
vmappable over seeds.

Schedule (as the reference implementation): ``seed_steps`` steps of uniform random actions; one
burst of ``seed_steps`` updates; then per environment step one MPPI plan (with exploration
noise), one step, one stored transition and one update, until ``total_steps``. The schedule is
cut into iterations of ``steps_per_iteration`` steps (or updates): iterations [0, S) collect
random steps, [S, 2S) run the burst, the rest run online steps (S = ``seed_steps /
steps_per_iteration``). ``update(state, index)`` picks the phase from the iteration index with
`lax.switch`; the index is never batched under `vmap`, so the switch stays a real branch. Every
random draw comes from the key carried in the state, split once per step or update, so the host
loop's chunking (`common.run_training`) does not change the result.

Replay: `x8jax.agents.replay.ReplayBuffer` of transitions with ``done``; windows that cross an
episode end are masked after it, and the true next observation (``info["final_obs"]``) is stored
so a truncated step still has its target.

Metrics per iteration, one structure in every phase (NaN where a phase has no value): the mean
return and length of the episodes that ended in it, the mean reward per step, and the mean of
each loss term over its updates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from x8jax.agents.common import EpisodeStats, Trainer, mean_finished, train_from
from x8jax.agents.replay import ReplayBuffer
from x8jax.agents.tdmpc2 import world_model as wm
from x8jax.agents.tdmpc2.config import TDMPC2Config
from x8jax.agents.tdmpc2.losses import Batch, policy_loss, world_model_loss
from x8jax.agents.tdmpc2.planner import initial_mean, plan, planner_policy
from x8jax.env import ACTION_SIZE, OBS_SIZE, AttitudeEnv, EnvParams


def make_optimizers(config: TDMPC2Config):
    """World model: Adam, encoder lr x enc_lr_scale; policy prior: Adam eps 1e-5; both clipped."""
    def labels(params):
        return {k: jax.tree.map(lambda _: "encoder" if k == "encoder" else "rest", v)
                for k, v in params.items()}

    model = optax.chain(
        optax.clip_by_global_norm(config.grad_clip_norm),
        optax.multi_transform({"encoder": optax.adam(config.lr * config.enc_lr_scale),
                               "rest": optax.adam(config.lr)}, labels))
    policy = optax.chain(optax.clip_by_global_norm(config.grad_clip_norm),
                         optax.adam(config.lr, eps=1e-5))
    return model, policy


def model_part(params) -> dict:
    return {k: params[k] for k in wm.MODEL_PARTS}


def empty_replay(config: TDMPC2Config, dtype) -> ReplayBuffer:
    """A ring for ``buffer_size`` transitions (obs, action, reward, true next obs, done)."""
    example = {"obs": jnp.zeros((OBS_SIZE,), dtype), "action": jnp.zeros((ACTION_SIZE,), dtype),
               "reward": jnp.zeros((), dtype), "next_obs": jnp.zeros((OBS_SIZE,), dtype),
               "done": jnp.zeros((), bool)}
    return ReplayBuffer.create(example, config.buffer_size)


def sample_batch(buffer: ReplayBuffer, key, config: TDMPC2Config) -> Batch:
    """``batch_size`` windows of ``horizon`` steps: o_0, then each step's true next observation."""
    window, mask = buffer.sample_sequences(key, config.batch_size, config.horizon)
    return Batch(obs=jnp.concatenate([window["obs"][:1], window["next_obs"]]),
                 action=window["action"], reward=window["reward"],
                 mask=mask.astype(window["reward"].dtype))


@struct.dataclass
class TrainState:
    params: dict  # the world model and policy prior (what the planner and evaluation use)
    target_q: dict
    model_opt_state: optax.OptState
    policy_opt_state: optax.OptState
    scale: jnp.ndarray  # running 5-95 percentile range of Q
    buffer: ReplayBuffer
    env_state: object
    obs: jnp.ndarray
    plan_mean: jnp.ndarray  # (H, A) warm start of the next plan
    episodes: EpisodeStats  # return and length of the episode in progress (scalars)
    key: jnp.ndarray


def nan_like(shapes) -> dict:
    """NaN arrays of the given shapes and dtypes (``jax.eval_shape`` output)."""
    return jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)


def init_state(config: TDMPC2Config, optimizers, env: AttitudeEnv, env_params: EnvParams,
               key) -> TrainState:
    """Fresh weights (target heads = Q heads), optimiser states, an empty replay, a reset."""
    model_tx, policy_tx = optimizers
    k_params, k_env, key = jax.random.split(key, 3)
    params = wm.init_params(config, k_params, OBS_SIZE, ACTION_SIZE)
    obs, env_state = env.reset(k_env, env_params)
    dtype = obs.dtype
    return TrainState(
        params=params, target_q=jax.tree.map(jnp.copy, params["q"]),
        model_opt_state=model_tx.init(model_part(params)),
        policy_opt_state=policy_tx.init(params["policy"]), scale=jnp.ones((), dtype),
        buffer=empty_replay(config, dtype), env_state=env_state, obs=obs,
        plan_mean=initial_mean(config, dtype),
        episodes=EpisodeStats(jnp.zeros((), dtype), jnp.zeros((), jnp.int32)), key=key)


def env_step(env: AttitudeEnv, env_params: EnvParams, state: TrainState, action, plan_mean,
             key):
    """Step, store the transition, reset the plan's warm start at an episode end; returns the
    state and the step's record (reward, done, the finished episode's return and length)."""
    obs, env_state, reward, terminated, truncated, info = env.step(
        key, state.env_state, action, env_params)
    done = terminated | truncated
    transition = {"obs": state.obs, "action": action, "reward": reward,
                  "next_obs": info["final_obs"], "done": done}
    episodes, finished_return, finished_length = state.episodes.step(reward, done)
    state = state.replace(buffer=state.buffer.add(jax.tree.map(lambda x: x[None], transition)),
                          env_state=env_state, obs=obs, episodes=episodes,
                          plan_mean=jnp.where(done, jnp.zeros_like(plan_mean), plan_mean))
    return state, {"reward": reward, "done": done, "finished_return": finished_return,
                   "finished_length": finished_length}


def learn(config: TDMPC2Config, optimizers, state: TrainState, key):
    """One world-model and policy-prior update on a replayed batch, then the target heads;
    returns the state and the loss terms."""
    model_tx, policy_tx = optimizers
    k_sample, k_model, k_policy = jax.random.split(key, 3)
    batch = sample_batch(state.buffer, k_sample, config)
    params = state.params
    model_params = model_part(params)
    (total, (latents, terms)), grads = jax.value_and_grad(world_model_loss, has_aux=True)(
        model_params, params["policy"], state.target_q, batch, config, k_model)
    updates, model_opt_state = model_tx.update(grads, state.model_opt_state, model_params)
    model_params = optax.apply_updates(model_params, updates)
    (_, (scale, pi_terms)), pi_grads = jax.value_and_grad(policy_loss, has_aux=True)(
        params["policy"], model_params["q"], latents, batch.mask, state.scale, config, k_policy)
    pi_updates, policy_opt_state = policy_tx.update(pi_grads, state.policy_opt_state,
                                                    params["policy"])
    policy = optax.apply_updates(params["policy"], pi_updates)
    target_q = jax.tree.map(lambda t, q: t + config.tau * (q - t), state.target_q,
                            model_params["q"])
    state = state.replace(params={**model_params, "policy": policy}, target_q=target_q,
                          model_opt_state=model_opt_state, policy_opt_state=policy_opt_state,
                          scale=scale)
    return state, {"model_loss": total, **terms, **pi_terms}


def flight_metrics(records) -> dict:
    """An iteration's steps: mean return and length of the episodes that ended (NaN if none),
    mean reward per step."""
    episode_return, episode_length = mean_finished(
        records["finished_return"], records["finished_length"], records["done"])
    return {"episode_return": episode_return, "episode_length": episode_length,
            "mean_reward": records["reward"].mean()}


def make_trainer(config: TDMPC2Config, env_params: EnvParams) -> Trainer:
    """TD-MPC2 on ``env_params`` as a `Trainer` of ``config.num_iterations`` iterations.

    No vmappable hyperparameters (``default_hyper`` is ``()``) and no untrained evaluation (the
    planner costs too much to fly inside training); ``policy_params`` is the whole model, which
    `planner_policy(config)` flies."""
    env = AttitudeEnv()
    model = wm.model_functions(config)
    optimizers = make_optimizers(config)
    seed_iterations = config.seed_iterations

    def random_step(state: TrainState):
        key, k_action, k_env = jax.random.split(state.key, 3)
        action = jax.random.uniform(k_action, (ACTION_SIZE,), state.obs.dtype, -1.0, 1.0)
        return env_step(env, env_params, state.replace(key=key), action, state.plan_mean, k_env)

    def burst_update(state: TrainState):
        key, k_update = jax.random.split(state.key)
        return learn(config, optimizers, state.replace(key=key), k_update)

    def online_step(state: TrainState):
        key, k_plan, k_env, k_update = jax.random.split(state.key, 4)
        action, plan_mean = plan(config, model, state.params, state.obs, state.plan_mean, k_plan,
                                 explore=True)
        state, record = env_step(env, env_params, state.replace(key=key), action, plan_mean,
                                 k_env)
        state, losses = learn(config, optimizers, state, k_update)
        return state, (record, losses)

    def repeat(body, state):
        """``body`` ``steps_per_iteration`` times, its outputs stacked."""
        return jax.lax.scan(lambda s, _: body(s), state, None, length=config.steps_per_iteration)

    def collect(state: TrainState):
        state, records = repeat(random_step, state)
        return state, flight_metrics(records)

    def burst(state: TrainState):
        state, losses = repeat(burst_update, state)
        return state, jax.tree.map(jnp.mean, losses)

    def online(state: TrainState):
        state, (records, losses) = repeat(online_step, state)
        return state, {**flight_metrics(records), **jax.tree.map(jnp.mean, losses)}

    def update(state: TrainState, index):
        """Iteration ``index``: collect, burst or online; metrics a phase lacks are NaN."""
        structure = jax.eval_shape(online, state)[1]  # online iterations report every metric

        def filled(run):
            def branch(s):
                s, metrics = run(s)
                return s, {**nan_like(structure), **metrics}
            return branch

        which = (index >= seed_iterations).astype(jnp.int32) + (index >= 2 * seed_iterations)
        return jax.lax.switch(which, [filled(collect), filled(burst), filled(online)], state)

    return Trainer(init=lambda key, hyper: (init_state(config, optimizers, env, env_params, key),
                                            {}),
                   update=update, policy_params=lambda s: s.params,
                   policy=planner_policy(config), num_iterations=config.num_iterations,
                   env_steps_per_iteration=config.steps_per_iteration, env_steps_init=0,
                   default_hyper=(), env_steps_schedule=config.env_steps_after)


def make_train(config: TDMPC2Config, env_params: EnvParams):
    """``train(key, hyper=None) -> {"policy_params", "metrics", "eval_untrained"}``, the whole
    schedule for one seed in one program."""
    return train_from(make_trainer(config, env_params))
