"""TD-MPC2 training as a `trainer.Trainer`: environment to update in one compiled program,
vmappable over seeds.

Schedule (as the reference implementation): ``seed_steps`` steps of uniform random actions; one
burst of ``seed_steps`` updates; then per environment step one MPPI plan (with exploration
noise), one step, one stored transition and one update, until ``total_steps``. Ours, beyond the
paper (all 1 in its settings): ``num_envs`` environments per seed step as one batch, planned for
by one vmapped planner; each vector step is followed by ``updates_per_step`` updates (the burst
keeps that ratio: ``updates_per_step`` per vector step of the seed phase); ``action_repeat``
holds each action for k frames, and the stored transition is the k-frame step with the rewards
summed; ``collect_with="prior"`` acts a sample of the policy prior instead of a plan
(`collect_actions`); ``td_steps`` n > 1 replays windows n - 1 steps longer for n-step value
targets (`losses.td_targets`). The schedule is cut into iterations of ``steps_per_iteration``
vector steps (or as many rounds of updates): iterations [0, S) collect random steps, [S, 2S) run
the burst, the rest run online steps (S = ``seed_steps / env_steps_per_iteration``).
``update(state, index)`` picks the phase from the iteration index with
`lax.switch`; the index is never batched under `vmap`, so the switch stays a real branch. Every
random draw comes from the key carried in the state, split once per step or update, so the host
loop's chunking (`host_loop.run_training`) does not change the result.

Replay: `x8jax.agents.replay.ReplayBuffer` of vector steps (one transition per environment) with
``done``; a sampled window follows one environment, drawn per window; windows that cross an
episode end are masked after it, and the true next observation (``info["final_obs"]``) is stored
so a truncated step still has its target.

Metrics per iteration, one structure in every phase (NaN where a phase has no value): the mean
return and length (in frames) of the episodes that ended in it, the mean reward per frame, and
the mean of each loss term over its updates.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from x8jax.agents.replay import ReplayBuffer
from x8jax.agents.tdmpc2 import world_model as wm
from x8jax.agents.tdmpc2.config import TDMPC2Config
from x8jax.agents.tdmpc2.losses import Batch, policy_loss, world_model_loss
from x8jax.agents.tdmpc2.planner import evaluation_policy, initial_mean, plan
from x8jax.agents.trainer import EpisodeStats, Trainer, mean_finished, train_from
from x8jax.task.env import ACTION_SIZE, OBS_SIZE, AttitudeEnv, EnvParams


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
    """A ring of ``buffer_size / num_envs`` vector steps, each one transition (obs, action,
    reward, true next obs, done) per environment: leaves (slots, num_envs, ...)."""
    n = config.num_envs
    example = {"obs": jnp.zeros((n, OBS_SIZE), dtype), "action": jnp.zeros((n, ACTION_SIZE), dtype),
               "reward": jnp.zeros((n,), dtype), "next_obs": jnp.zeros((n, OBS_SIZE), dtype),
               "done": jnp.zeros((n,), bool)}
    return ReplayBuffer.create(example, config.buffer_size // n)


def sample_batch(buffer: ReplayBuffer, key, config: TDMPC2Config) -> Batch:
    """``batch_size`` windows of ``config.window`` steps, each of one environment drawn
    uniformly: o_0, then each step's true next observation."""
    k_windows, k_envs = jax.random.split(key)
    window, mask = buffer.sample_sequences(k_windows, config.batch_size, config.window)
    env = jax.random.randint(k_envs, (config.batch_size,), 0, config.num_envs)
    pick = lambda x: x[:, jnp.arange(config.batch_size), env]  # (H, B, envs, ...) -> (H, B, ...)
    window, mask = jax.tree.map(pick, window), pick(mask)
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
    env_state: object  # batched over the num_envs environments, as the fields below
    obs: jnp.ndarray  # (num_envs, obs)
    plan_mean: jnp.ndarray  # (num_envs, H, A) warm starts of the next plans
    episodes: EpisodeStats  # return and length (frames) of the episodes in progress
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
    obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(k_env, config.num_envs), env_params)
    dtype = obs.dtype
    return TrainState(
        params=params, target_q=jax.tree.map(jnp.copy, params["q"]),
        model_opt_state=model_tx.init(model_part(params)),
        policy_opt_state=policy_tx.init(params["policy"]), scale=jnp.ones((), dtype),
        buffer=empty_replay(config, dtype), env_state=env_state, obs=obs,
        plan_mean=jnp.zeros((config.num_envs,) + initial_mean(config).shape, dtype),
        episodes=EpisodeStats.create(config.num_envs, dtype), key=key)


def held_action_step(env: AttitudeEnv, env_params: EnvParams, repeat: int, env_state, obs,
                     episodes: EpisodeStats, action, key):
    """One environment holding ``action`` for ``repeat`` frames, or until its episode ends (the
    frames after that are skipped: state, observation and statistics stay those of the new
    episode's start). Returns (env_state, obs, episodes, transition, frame records)."""
    def frame(carry, k):
        env_state, obs, episodes, reward_sum, done, next_obs = carry
        new_obs, new_state, reward, terminated, truncated, info = env.step(
            k, env_state, action, env_params)
        live, ended = ~done, terminated | truncated
        stepped, finished_return, finished_length = episodes.step(reward, ended)
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(live, a, b), new, old)
        carry = (keep(new_state, env_state), keep(new_obs, obs), keep(stepped, episodes),
                 reward_sum + jnp.where(live, reward, 0.0), done | ended,
                 keep(info["final_obs"], next_obs))
        record = {"reward": jnp.where(live, reward, 0.0), "live": live, "done": live & ended,
                  "finished_return": jnp.where(live, finished_return, 0.0),
                  "finished_length": jnp.where(live, finished_length, 0)}
        return carry, record

    start = (env_state, obs, episodes, jnp.zeros((), obs.dtype), jnp.zeros((), bool), obs)
    (env_state, new_obs, episodes, reward, done, next_obs), frames = jax.lax.scan(
        frame, start, jax.random.split(key, repeat))
    transition = {"obs": obs, "action": action, "reward": reward, "next_obs": next_obs,
                  "done": done}
    return env_state, new_obs, episodes, transition, frames


def env_step(config: TDMPC2Config, env: AttitudeEnv, env_params: EnvParams, state: TrainState,
             action, plan_mean, key):
    """One vector step (``action`` (num_envs, A), each held ``action_repeat`` frames): store the
    transitions, reset the plans' warm starts at episode ends; returns the state and the
    frames' records (reward, live, done, the finished episodes' returns and lengths)."""
    step = lambda *args: held_action_step(env, env_params, config.action_repeat, *args)
    env_state, obs, episodes, transition, frames = jax.vmap(step)(
        state.env_state, state.obs, state.episodes, action,
        jax.random.split(key, config.num_envs))
    done = transition["done"][:, None, None]
    state = state.replace(buffer=state.buffer.add(jax.tree.map(lambda x: x[None], transition)),
                          env_state=env_state, obs=obs, episodes=episodes,
                          plan_mean=jnp.where(done, jnp.zeros_like(plan_mean), plan_mean))
    return state, frames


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
        params["policy"], model_params["q"], latents, batch.mask[:config.horizon], state.scale,
        config, k_policy)
    pi_updates, policy_opt_state = policy_tx.update(pi_grads, state.policy_opt_state,
                                                    params["policy"])
    policy = optax.apply_updates(params["policy"], pi_updates)
    target_q = jax.tree.map(lambda t, q: t + config.tau * (q - t), state.target_q,
                            model_params["q"])
    state = state.replace(params={**model_params, "policy": policy}, target_q=target_q,
                          model_opt_state=model_opt_state, policy_opt_state=policy_opt_state,
                          scale=scale)
    return state, {"model_loss": total, **terms, **pi_terms}


def collect_actions(config: TDMPC2Config, model: wm.ModelFunctions, state: TrainState, key):
    """What every environment acts while training, (num_envs, A), and the plans' next warm
    starts: one exploring plan each, batched; with ``collect_with="prior"`` (ours) a sample of
    the policy prior instead, the warm starts kept."""
    if config.collect_with == "prior":
        z = model.encode(state.params, state.obs)
        return model.prior_action(state.params, z, key), state.plan_mean

    def one(obs, mean, k):
        return plan(config, model, state.params, obs, mean, k, explore=True)
    return jax.vmap(one)(state.obs, state.plan_mean, jax.random.split(key, config.num_envs))


def flight_metrics(records) -> dict:
    """An iteration's frames: mean return and length of the episodes that ended (NaN if none),
    mean reward per frame flown."""
    episode_return, episode_length = mean_finished(
        records["finished_return"], records["finished_length"], records["done"])
    return {"episode_return": episode_return, "episode_length": episode_length,
            "mean_reward": records["reward"].sum() / records["live"].sum()}


def make_trainer(config: TDMPC2Config, env_params: EnvParams) -> Trainer:
    """TD-MPC2 on ``env_params`` as a `Trainer` of ``config.num_iterations`` iterations.

    No vmappable hyperparameters (``default_hyper`` is ``()``) and no untrained evaluation (the
    planner costs too much to fly inside training); ``policy_params`` is the whole model, which
    `evaluation_policy(config)` flies."""
    env = AttitudeEnv(edge_targets=config.edge_targets)
    model = wm.model_functions(config)
    optimizers = make_optimizers(config)
    seed_iterations = config.seed_iterations

    def random_step(state: TrainState):
        key, k_action, k_env = jax.random.split(state.key, 3)
        action = jax.random.uniform(k_action, (config.num_envs, ACTION_SIZE), state.obs.dtype,
                                    -1.0, 1.0)
        return env_step(config, env, env_params, state.replace(key=key), action,
                        state.plan_mean, k_env)

    def burst_update(state: TrainState):
        key, k_update = jax.random.split(state.key)
        return learn(config, optimizers, state.replace(key=key), k_update)

    def online_step(state: TrainState):
        key, k_plan, k_env = jax.random.split(state.key, 3)
        action, plan_mean = collect_actions(config, model, state, k_plan)
        state, records = env_step(config, env, env_params, state.replace(key=key), action,
                                  plan_mean, k_env)
        state, losses = repeat(burst_update, state, config.updates_per_step)
        return state, (records, losses)

    def repeat(body, state, length):
        """``body`` ``length`` times, its outputs stacked."""
        return jax.lax.scan(lambda s, _: body(s), state, None, length=length)

    def collect(state: TrainState):
        state, records = repeat(random_step, state, config.steps_per_iteration)
        return state, flight_metrics(records)

    def burst(state: TrainState):
        state, losses = repeat(burst_update, state,
                               config.steps_per_iteration * config.updates_per_step)
        return state, jax.tree.map(jnp.mean, losses)

    def online(state: TrainState):
        state, (records, losses) = repeat(online_step, state, config.steps_per_iteration)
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
                   policy=evaluation_policy(config), num_iterations=config.num_iterations,
                   env_steps_per_iteration=config.env_steps_per_iteration, env_steps_init=0,
                   default_hyper=(), env_steps_schedule=config.env_steps_after)


def make_train(config: TDMPC2Config, env_params: EnvParams):
    """``train(key, hyper=None) -> {"policy_params", "metrics", "eval_untrained"}``, the whole
    schedule for one seed in one program."""
    return train_from(make_trainer(config, env_params))
