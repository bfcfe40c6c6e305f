"""TD-MPC2 training, environment to update in one compiled program, vmappable over seeds.

Schedule (as the reference implementation): ``seed_steps`` steps of uniform random actions; one
burst of ``seed_steps`` updates; then per environment step one MPPI plan (with exploration
noise), one step, one stored transition and one update, until ``total_steps``. The replay buffer
lives on the device; subsequences that cross an episode end are masked after it (the true next
observation, ``info["final_obs"]``, is stored so a truncated step still has its target).

``make_train(config, env_params) -> train(key)`` runs all of it; ``jax.jit(jax.vmap(train))``
trains several seeds at once. The phases (`make_phases`) loop a traced number of times, so
`train_seeds` runs them in chunks for progress lines with one compiled program per phase:
every random draw comes from the key carried in the state, split once per step or update, so
chunking does not change the result. Per-chunk metrics are sums over the loop.
"""

from __future__ import annotations

import functools
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from x8jax.agents.resume import load_progress, save_progress
from x8jax.agents.tdmpc2 import world_model as wm
from x8jax.agents.tdmpc2.config import TDMPC2Config
from x8jax.agents.tdmpc2.losses import Batch, policy_loss, world_model_loss
from x8jax.agents.tdmpc2.planner import initial_mean, plan
from x8jax.env import ACTION_SIZE, OBS_SIZE, AttitudeEnv, EnvParams


# ---------------------------------------------------------------- replay buffer

@struct.dataclass
class ReplayBuffer:
    """A ring of transitions; ``count`` = transitions ever added (the write slot is count % N)."""

    obs: jnp.ndarray  # (N, obs)
    action: jnp.ndarray  # (N, A)
    reward: jnp.ndarray  # (N,)
    next_obs: jnp.ndarray  # (N, obs) the true next observation (the final one at an episode end)
    done: jnp.ndarray  # (N,) the episode ended with this transition
    count: jnp.ndarray  # int32

    @classmethod
    def create(cls, size: int, dtype):
        return cls(obs=jnp.zeros((size, OBS_SIZE), dtype),
                   action=jnp.zeros((size, ACTION_SIZE), dtype), reward=jnp.zeros((size,), dtype),
                   next_obs=jnp.zeros((size, OBS_SIZE), dtype), done=jnp.zeros((size,), bool),
                   count=jnp.asarray(0, jnp.int32))

    @property
    def capacity(self) -> int:
        return self.reward.shape[0]

    def add(self, obs, action, reward, next_obs, done) -> "ReplayBuffer":
        i = self.count % self.capacity
        return self.replace(obs=self.obs.at[i].set(obs), action=self.action.at[i].set(action),
                            reward=self.reward.at[i].set(reward),
                            next_obs=self.next_obs.at[i].set(next_obs),
                            done=self.done.at[i].set(done), count=self.count + 1)

    def sample(self, key, batch_size: int, horizon: int) -> Batch:
        """Uniform subsequences of ``horizon`` consecutive transitions, oldest to newest."""
        n = self.capacity
        stored = jnp.minimum(self.count, n)
        oldest = jnp.where(self.count > n, self.count % n, 0)
        offset = jax.random.randint(key, (batch_size,), 0, stored - horizon + 1)
        index = (oldest + offset[None, :] + jnp.arange(horizon)[:, None]) % n  # (H, B)
        done = self.done[index]
        # Step t counts while no earlier step of the window ended an episode.
        mask = jnp.cumprod(jnp.concatenate([jnp.ones_like(done[:1]), ~done[:-1]]), axis=0)
        obs = jnp.concatenate([self.obs[index[:1]], self.next_obs[index]])
        return Batch(obs=obs, action=self.action[index], reward=self.reward[index],
                     mask=mask.astype(self.reward.dtype))


# ---------------------------------------------------------------- optimisers and state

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
    episode_return: jnp.ndarray  # of the episode in progress
    key: jnp.ndarray


class Phases(NamedTuple):
    """The phases of training for one seed; each loop count is a traced integer.

    ``init(key, env_params) -> state``; the others ``(state, env_params, count) -> (state,
    metric sums)``: ``collect_seed`` steps with uniform random actions, ``seed_updates`` updates
    without acting, ``online`` plans, steps, stores and updates.
    """

    init: Callable
    collect_seed: Callable
    seed_updates: Callable
    online: Callable


def accumulate(body, state, count, zero_metrics):
    """Run ``body(state) -> (state, metrics)`` ``count`` times, summing the metrics."""
    def step(_, carry):
        state, sums = carry
        state, metrics = body(state)
        return state, jax.tree.map(jnp.add, sums, metrics)

    return jax.lax.fori_loop(0, count, step, (state, zero_metrics))


def make_phases(config: TDMPC2Config) -> Phases:
    env = AttitudeEnv()
    model = wm.model_functions(config)
    model_tx, policy_tx = make_optimizers(config)

    def init(key, env_params):
        k_params, k_env, key = jax.random.split(key, 3)
        params = wm.init_params(config, k_params, OBS_SIZE, ACTION_SIZE)
        obs, env_state = env.reset(k_env, env_params)
        dtype = obs.dtype
        return TrainState(
            params=params, target_q=jax.tree.map(jnp.copy, params["q"]),
            model_opt_state=model_tx.init(model_part(params)),
            policy_opt_state=policy_tx.init(params["policy"]), scale=jnp.ones((), dtype),
            buffer=ReplayBuffer.create(config.buffer_size, dtype), env_state=env_state, obs=obs,
            plan_mean=initial_mean(config, dtype), episode_return=jnp.zeros((), dtype), key=key)

    def env_step(state: TrainState, env_params, action, plan_mean, key):
        obs, env_state, reward, terminated, truncated, info = env.step(
            key, state.env_state, action, env_params)
        done = terminated | truncated
        buffer = state.buffer.add(state.obs, action, reward, info["final_obs"], done)
        episode_return = state.episode_return + reward
        metrics = {"steps": jnp.ones((), jnp.int32), "reward": reward,
                   "episodes": done.astype(jnp.int32),
                   "episode_return": jnp.where(done, episode_return, 0.0)}
        state = state.replace(buffer=buffer, env_state=env_state, obs=obs,
                              plan_mean=jnp.where(done, jnp.zeros_like(plan_mean), plan_mean),
                              episode_return=jnp.where(done, 0.0, episode_return))
        return state, metrics

    def update(state: TrainState, key):
        k_sample, k_model, k_policy = jax.random.split(key, 3)
        batch = state.buffer.sample(k_sample, config.batch_size, config.horizon)
        params = state.params
        model_params = model_part(params)
        (total, (latents, terms)), grads = jax.value_and_grad(world_model_loss, has_aux=True)(
            model_params, params["policy"], state.target_q, batch, config, k_model)
        updates, model_opt_state = model_tx.update(grads, state.model_opt_state, model_params)
        model_params = optax.apply_updates(model_params, updates)
        (_, (scale, pi_terms)), pi_grads = jax.value_and_grad(policy_loss, has_aux=True)(
            params["policy"], model_params["q"], latents, batch.mask, state.scale, config,
            k_policy)
        pi_updates, policy_opt_state = policy_tx.update(pi_grads, state.policy_opt_state,
                                                        params["policy"])
        policy = optax.apply_updates(params["policy"], pi_updates)
        target_q = jax.tree.map(lambda t, q: t + config.tau * (q - t), state.target_q,
                                model_params["q"])
        state = state.replace(params={**model_params, "policy": policy}, target_q=target_q,
                              model_opt_state=model_opt_state, policy_opt_state=policy_opt_state,
                              scale=scale)
        return state, {"updates": jnp.ones((), jnp.int32), "model_loss": total, **terms,
                       **pi_terms}

    def zeros_like_metrics(fn, *args):
        return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(fn, *args)[1])

    def random_step(state: TrainState, env_params):
        key, k_action, k_env = jax.random.split(state.key, 3)
        action = jax.random.uniform(k_action, (ACTION_SIZE,), state.obs.dtype, -1.0, 1.0)
        return env_step(state.replace(key=key), env_params, action, state.plan_mean, k_env)

    def update_step(state: TrainState):
        key, k_update = jax.random.split(state.key)
        return update(state.replace(key=key), k_update)

    def online_step(state: TrainState, env_params):
        key, k_plan, k_env, k_update = jax.random.split(state.key, 4)
        action, plan_mean = plan(config, model, state.params, state.obs, state.plan_mean, k_plan,
                                 explore=True)
        state, env_metrics = env_step(state.replace(key=key), env_params, action, plan_mean,
                                      k_env)
        state, update_metrics = update(state, k_update)
        return state, {**env_metrics, **update_metrics}

    def collect_seed(state, env_params, count):
        body = lambda s: random_step(s, env_params)
        return accumulate(body, state, count, zeros_like_metrics(body, state))

    def seed_updates(state, env_params, count):
        del env_params
        return accumulate(update_step, state, count, zeros_like_metrics(update_step, state))

    def online(state, env_params, count):
        body = lambda s: online_step(s, env_params)
        return accumulate(body, state, count, zeros_like_metrics(body, state))

    return Phases(init=init, collect_seed=collect_seed, seed_updates=seed_updates, online=online)


def make_train(config: TDMPC2Config, env_params: EnvParams):
    """``train(key) -> (state, metric sums per phase)``: the whole schedule for one seed."""
    phases = make_phases(config)

    def train(key):
        state = phases.init(key, env_params)
        state, seed_metrics = phases.collect_seed(state, env_params, config.seed_steps)
        state, burst_metrics = phases.seed_updates(state, env_params, config.seed_steps)
        state, online_metrics = phases.online(state, env_params,
                                              config.total_steps - config.seed_steps)
        return state, {"seed": seed_metrics, "burst": burst_metrics, "online": online_metrics}

    return train


# ---------------------------------------------------------------- host loop

@functools.lru_cache(maxsize=None)
def compiled_phases(config: TDMPC2Config) -> Phases:
    """The phases jitted and vmapped over seeds (state axis 0; env params and counts shared)."""
    phases = make_phases(config)
    return Phases(
        init=jax.jit(jax.vmap(phases.init, in_axes=(0, None))),
        **{name: jax.jit(jax.vmap(getattr(phases, name), in_axes=(0, None, None)),
                         donate_argnums=0)
           for name in ("collect_seed", "seed_updates", "online")})


def summarize(phase: str, metrics, seconds: float) -> dict:
    """Means per step (or update) and per finished episode, over seeds, of summed metrics."""
    m = jax.tree.map(lambda x: np.asarray(x, np.float64).sum(), jax.device_get(metrics))
    summary = {"phase": phase, "seconds": seconds}
    if "steps" in m:
        summary["episodes"] = int(m["episodes"])
        summary["return"] = m["episode_return"] / m["episodes"] if m["episodes"] else None
        summary["mean_reward"] = m["reward"] / max(m["steps"], 1)
    for name in ("model_loss", "consistency", "reward_loss", "value_loss", "pi_loss", "q_scale",
                 "prior_smoothness"):
        if name in m:
            summary[name] = m[name] / max(m["updates"], 1)
    return summary


def train_seeds(config: TDMPC2Config, env_params: EnvParams, keys, chunk_steps: int = 5000,
                progress: Callable | None = print, checkpoint: str | None = None):
    """Train ``keys`` (seeds, 2) seeds vmapped, in chunks of ``chunk_steps`` steps or updates.

    Returns (final TrainState with a leading seed axis, per-chunk summaries); the state equals
    ``jax.vmap(make_train(config, env_params))(keys)``'s. With ``checkpoint`` (a .npz path) the
    state and summaries are saved after every chunk, and a call with the same path resumes
    after the last saved chunk, with the same final bits.
    """
    if chunk_steps < 1:
        raise ValueError(f"chunk_steps must be at least 1, got {chunk_steps}")
    phases = compiled_phases(config)
    log = progress or (lambda *_: None)
    n_seeds = int(np.shape(keys)[0])
    start = time.time()
    state = phases.init(jnp.asarray(keys), env_params)
    schedule = [("seed", phases.collect_seed, 0, config.seed_steps),
                ("burst", phases.seed_updates, 0, config.seed_steps),
                ("online", phases.online, config.seed_steps, config.total_steps)]
    position = {"phase": 0, "done": 0, "history": []}
    saved = None if checkpoint is None else load_progress(checkpoint, state)
    if saved is not None:
        state, position = saved
        log(f"  tdmpc2: resumed from {checkpoint} in phase {schedule[position['phase']][0]} at "
            f"{position['done']:,}")
    history = position["history"]
    for index, (phase, fn, first, last) in enumerate(schedule):
        if index < position["phase"]:
            continue
        done = position["done"] if index == position["phase"] else first
        while done < last:
            count = min(chunk_steps, last - done)
            t0 = time.time()
            state, metrics = fn(state, env_params, count)
            jax.block_until_ready(metrics)
            done += count
            summary = {**summarize(phase, metrics, time.time() - t0), "steps": done}
            history.append({k: v if isinstance(v, (str, int, type(None))) else float(v)
                            for k, v in summary.items()})
            if checkpoint is not None:
                save_progress(checkpoint, state, {"phase": index, "done": done,
                                                  "history": history})
            text = "  ".join(f"{k} {summary[k]:.4g}" for k in
                             ("return", "mean_reward", "model_loss", "value_loss", "pi_loss",
                              "q_scale") if summary.get(k) is not None)
            log(f"  tdmpc2 {phase}: {done:,}/{config.total_steps:,}  "
                f"{count * n_seeds / summary['seconds']:,.1f} seed-steps/s  {text}  "
                f"({time.time() - start:.0f} s elapsed)")
    return state, history
