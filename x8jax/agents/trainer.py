"""The trainer contract every agent implements, `train` built from it, and the pieces every
trainer's ``update`` is built from: periodic evaluation, episode statistics, Adam.

A `Trainer` splits one training run into ``num_iterations`` iterations (a PPO update with its
rollout; a block of SAC steps with their updates; a block of TD-MPC2 random steps, burst updates
or planned steps). ``train(key, hyper)`` is ``init`` followed by
`run_iterations` (one while loop over the iteration index): one compiled program, vmappable over
keys and hyperparameters. `x8jax.agents.host_loop.run_training` calls the same while loop from a
host loop, a few iterations per call, to print progress. The iteration's randomness lives in the
state, so the chunking changes nothing: any chunk sizes give bit-identical results. Against the
single program the agreement is to float rounding only (XLA compiles the loop differently when
it is fused with `init`; measured ~1e-7 after the first iterations), which training then
amplifies.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from x8jax.task.env import EnvParams
from x8jax.task.evaluate import episode_metrics, rollout_targets, summarize_episodes
from x8jax.task.policies import Policy
from x8jax.task.targets import targets_rad


class Trainer(NamedTuple):
    """One algorithm bound to a config and environment settings.

    ``update`` returns metrics of one structure on every iteration (NaN where an iteration has
    no value), with ``episode_return`` among them. Iterations step the environment uniformly
    (``env_steps_init + i * env_steps_per_iteration`` steps after i of them) unless
    ``env_steps_schedule`` says otherwise (TD-MPC2's burst iterations step none)."""

    init: Callable  # (key, hyper) -> (state, untrained evaluation dict, possibly empty)
    update: Callable  # (state, iteration index) -> (state, metrics dict)
    policy_params: Callable  # state -> parameters of `policy`
    policy: Policy
    num_iterations: int
    env_steps_per_iteration: int  # per seed; init's random steps are counted in env_steps_init
    env_steps_init: int
    default_hyper: Any  # the vmappable hyperparameters (a pytree; () when there are none)
    env_steps_schedule: Callable[[int], int] | None = None  # iterations -> env steps per model

    def env_steps_after(self, iterations: int) -> int:
        """Environment steps per model after ``iterations`` iterations, init's included."""
        if self.env_steps_schedule is not None:
            return self.env_steps_schedule(iterations)
        return self.env_steps_init + iterations * self.env_steps_per_iteration

    @property
    def total_env_steps(self) -> int:
        """Environment steps per model over the whole run, random steps included."""
        return self.env_steps_after(self.num_iterations)


def train_from(trainer: Trainer) -> Callable:
    """``train(key, hyper=None) -> {"policy_params", "metrics", "eval_untrained"}``, one program.

    ``metrics`` holds one entry per iteration (learning curves; the periodic evaluation's
    ``eval_rmse`` / ``eval_fluct`` are NaN on iterations without an evaluation).
    """
    def train(key, hyper=None):
        hyper = trainer.default_hyper if hyper is None else hyper
        state, eval_untrained = trainer.init(key, hyper)
        state, metrics = run_iterations(trainer, state, empty_metrics(trainer, state),
                                        jnp.asarray(0, jnp.int32),
                                        jnp.asarray(trainer.num_iterations, jnp.int32))
        return {"policy_params": trainer.policy_params(state), "metrics": metrics,
                "eval_untrained": eval_untrained}
    return train


def model_hyper(key, hyper):
    """The start of every trainer's ``init``: ``key`` checked to be one model's PRNG key (train
    is vmapped over keys), ``hyper`` as arrays of the default float dtype."""
    chex.assert_shape(jax.random.key_data(key), (2,),
                      custom_message="one PRNG key per model; vmap train over keys")
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.zeros(()).dtype), hyper)


def reset_envs(env, env_params: EnvParams, key, num_envs: int):
    """``num_envs`` environments reset from keys split off ``key``: (obs, env_state)."""
    return jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, num_envs), env_params)


def empty_metrics(trainer: Trainer, state) -> dict:
    """A zero row per iteration for every metric ``update`` reports."""
    _, shapes = jax.eval_shape(trainer.update, state, jnp.asarray(0, jnp.int32))
    return jax.tree.map(lambda s: jnp.zeros((trainer.num_iterations,) + s.shape, s.dtype),
                        shapes)


def run_iterations(trainer: Trainer, state, metrics: dict, start, stop):
    """Iterations ``start`` ... ``stop - 1`` in one while loop; iteration i's metrics go to row i.

    ``start`` and ``stop`` are traced, so every chunk of a host loop runs one compiled loop,
    and the iteration index is never batched under `vmap`."""
    def body(carry):
        i, state, metrics = carry
        state, m = trainer.update(state, i)
        return i + 1, state, jax.tree.map(lambda rows, x: rows.at[i].set(x), metrics, m)

    _, state, metrics = jax.lax.while_loop(lambda c: c[0] < stop, body, (start, state, metrics))
    return state, metrics


def stack_trees(trees):
    """Stack same-shaped pytrees along a new leading axis (hyperparameters per trained model)."""
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def broadcast_hyper(hyper, n: int):
    """``hyper`` repeated for ``n`` models (a leading axis on every field)."""
    return jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (n,) + jnp.shape(x)), hyper)


def make_periodic_eval(policy: Policy, env_params: EnvParams, targets_per_set: int,
                       num_steps: int) -> Callable:
    """``evaluate(policy_params) -> {"eval_rmse", "eval_fluct"}``: deterministic episodes of
    ``num_steps`` on the first ``targets_per_set`` easy and medium targets, cheap enough to run
    inside training."""
    targets = jnp.asarray(np.concatenate([targets_rad("easy")[:targets_per_set],
                                          targets_rad("medium")[:targets_per_set]]),
                          env_params.target_low.dtype)

    def evaluate(policy_params):
        traj = rollout_targets(policy, policy_params, env_params, targets, jax.random.PRNGKey(0),
                               num_steps)
        summary = summarize_episodes(episode_metrics(traj))
        return {"eval_rmse": summary["rmse"], "eval_fluct": summary["fluct"]}
    return evaluate


def maybe_evaluate(evaluate: Callable, policy_params, index, every: int, last: int) -> dict:
    """``evaluate`` after iterations every, 2 every, ... and the last one; NaN otherwise.

    ``index`` is the iteration number, never batched across models, so this stays a real
    branch under `vmap`."""
    due = ((index + 1) % every == 0) | (index == last)
    shapes = jax.eval_shape(evaluate, policy_params)
    skip = lambda _: jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)
    return jax.lax.cond(due, evaluate, skip, policy_params)


@struct.dataclass
class EpisodeStats:
    """Undiscounted return and length of each environment's current episode (raw reward)."""

    episode_return: jnp.ndarray
    episode_length: jnp.ndarray

    @classmethod
    def create(cls, num_envs: int, dtype=None):
        dtype = jnp.zeros(()).dtype if dtype is None else dtype
        return cls(jnp.zeros((num_envs,), dtype), jnp.zeros((num_envs,), jnp.int32))

    def step(self, reward, done):
        """(new stats, returns of the episodes that just ended (0 elsewhere), their lengths)."""
        ret, length = self.episode_return + reward, self.episode_length + 1
        finished_ret, finished_len = jnp.where(done, ret, 0.0), jnp.where(done, length, 0)
        return (EpisodeStats(jnp.where(done, 0.0, ret), jnp.where(done, 0, length)),
                finished_ret, finished_len)


def mean_finished(returns, lengths, done):
    """Mean return and length of the episodes that ended in a batch of steps (NaN if none)."""
    count = done.sum()
    safe = jnp.maximum(count, 1)
    nan = jnp.asarray(jnp.nan, returns.dtype)
    return (jnp.where(count > 0, returns.sum() / safe, nan),
            jnp.where(count > 0, lengths.sum() / safe, nan))


def finite_obs(obs):
    """Observations with non-finite entries (an airframe that left its bounds) set to 0, so a
    bootstrap value or a replayed transition can never poison the networks with NaN."""
    return jnp.where(jnp.isfinite(obs), obs, 0.0)


def adam(learning_rate, eps: float, max_grad_norm=None):
    """Adam with a (possibly traced, per-model) learning rate, optionally after global-norm
    clipping; built the same way at every call so its state has one structure."""
    parts = [] if max_grad_norm is None else [optax.clip_by_global_norm(max_grad_norm)]
    return optax.chain(*parts, optax.scale_by_adam(eps=eps), optax.scale(-learning_rate))
