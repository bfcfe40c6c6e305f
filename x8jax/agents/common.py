"""What the agents share: the trainer shape, `train` built from it, the chunked host loop with
progress, the periodic evaluation, episode statistics and the preset machinery of the configs.

A `Trainer` splits one training run into ``num_iterations`` iterations (a PPO update with its
rollout; a block of SAC steps with their updates; a block of TD-MPC2 random steps, burst updates
or planned steps). ``train(key, hyper)`` is ``init`` followed by
`run_iterations` (one while loop over the iteration index): one compiled program, vmappable over
keys and hyperparameters. `run_training` calls the same while loop from a host loop, a few
iterations per call, to print progress. The iteration's randomness lives in the state, so the
chunking changes nothing: any chunk sizes give bit-identical results. Against the single program
the agreement is to float rounding only (XLA compiles the loop differently when it is fused
with `init`; measured ~1e-7 after the first iterations), which training then amplifies.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from x8jax.agents import sharding
from x8jax.agents.interrupt import check_stop
from x8jax.agents.ranges import check_ranges
from x8jax.agents.resume import load_progress, save_progress
from x8jax.env import EnvParams
from x8jax.evaluate import episode_metrics, rollout_targets, summarize_episodes
from x8jax.policies import Policy
from x8jax.targets import targets_rad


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


@functools.lru_cache(maxsize=16)
def host_loop_programs(trainer: Trainer, mesh=None):
    """The jitted, vmapped init, metric allocation and iteration loop of a trainer (cached, so
    training again with the same trainer compiles nothing). With ``mesh``
    (`sharding.model_mesh`) every models' axis, in and out, is split over its devices (the
    batch a multiple of their count: `sharding.shard_models`); without, jit places it."""
    init = jax.vmap(trainer.init)
    allocate = jax.vmap(functools.partial(empty_metrics, trainer))
    loop = jax.vmap(functools.partial(run_iterations, trainer), in_axes=(0, 0, None, None))
    if mesh is None:
        return jax.jit(init), jax.jit(allocate), jax.jit(loop, donate_argnums=(0, 1))
    models, replicated = sharding.model_shardings(mesh)
    return (jax.jit(init, in_shardings=models, out_shardings=models),
            jax.jit(allocate, in_shardings=models, out_shardings=models),
            jax.jit(loop, in_shardings=(models, models, replicated, replicated),
                    out_shardings=models, donate_argnums=(0, 1)))


def run_training(trainer: Trainer, keys, hyper=None, progress: Callable | None = print,
                 label: str = "train", print_every_s: float = 15.0, chunk: int | None = None,
                 checkpoint: str | None = None, devices: int | None = None,
                 block_size: int | None = None, log_metrics: Callable | None = None):
    """Train every (key, hyper) pair at once from a host loop with progress lines.

    ``keys`` (n, 2); ``hyper`` a batch with leading axis n, or None for the config's values.
    Each call runs ``chunk`` iterations (default: about 20 calls in all). With ``checkpoint``
    (a .npz path) the state is saved after every chunk and a later call with the same path
    resumes from it, ending with the same bits as an uninterrupted run. Returns
    ``(result, timing)``: ``result`` equal to ``jax.vmap(train)(keys, hyper)``; ``timing`` with
    the seconds spent, the aggregate env-steps/s after the first (compiling) call and the
    iteration this call resumed from. A progress line gives the rate since the previous line
    (env-steps/s, or iterations/s over iterations that stepped no environment) and an ETA.
    The models are split over ``devices`` local devices (default: `sharding.fewest_devices`),
    padded to a multiple of them; with ``block_size`` B (default:
    `sharding.set_default_block_size`'s) they are trained in blocks of B by one program per
    device instead, which gives the same bits on any device count (`sharding.BlockPlacement`).
    The result and the checkpoint hold no padding, so a run resumes on any device count.
    Inside `interrupt.stop_on_signals` (the command line) a SIGINT or SIGTERM ends the loop
    after the current chunk and its checkpoint, raising `interrupt.Interrupted`.
    ``log_metrics(env_steps, {name: (n,) values})`` receives each progress line's metrics per
    model (`progress_scalars`), from this host loop, for TensorBoard or wandb.

    After every chunk the state's float leaves and the chunk's metrics are checked on device
    (one reduction per leaf, one transfer): a non-finite state value or an infinite metric
    (NaN alone marks "no value" in metrics) raises FloatingPointError naming the model(s),
    their keys, the iteration range and the leaves; the checkpoint then still holds the last
    good chunk, since it is saved only after the check passes.
    """
    n, total = keys.shape[0], trainer.num_iterations
    chunk = max(1, total // 20) if chunk is None else chunk
    hyper = broadcast_hyper(trainer.default_hyper, n) if hyper is None else hyper
    place = sharding.placement(devices, block_size, models=n)
    init, allocate, run = host_loop_programs(trainer, place.mesh)
    say = progress or (lambda *_: None)
    start = time.time()
    placed_keys, placed_hyper = place.split(place.place((keys, hyper)), 2)
    state, eval_untrained = place.split(place.map(init, placed_keys, placed_hyper), 2)
    metrics = place.map(allocate, state)
    resumed_from = 0
    saved = None if checkpoint is None else load_progress(
        checkpoint,
        sharding.unpadded_like(place.shapes(place.join(state, metrics, eval_untrained)), n))
    if saved is not None:
        progress_so_far, position = saved
        state, metrics, eval_untrained = place.split(place.place(progress_so_far), 3)
        resumed_from = position["next_iteration"]
        say(f"{label}: resumed from {checkpoint} at iteration {resumed_from}/{total}")
    jax.block_until_ready((state, metrics))
    init_s = time.time() - start
    last_print, first_done, first_stop = start, None, resumed_from
    window = None  # (time, iteration) the next line's rate counts from: after the first call
    for begin in range(resumed_from, total, chunk):
        stop = min(begin + chunk, total)
        state, metrics = place.split(place.map(
            run, state, metrics,
            replicated=(jnp.asarray(begin, jnp.int32), jnp.asarray(stop, jnp.int32))), 2)
        flags = place.gather(place.map(_nonfinite_flags, state, metrics,
                                       replicated=(begin, stop)))
        _raise_if_nonfinite(place.shapes(state), place.shapes(metrics), flags, begin, stop,
                            keys, label)
        if checkpoint is not None:
            save_progress(checkpoint, sharding.unpad(
                place.gather(place.join(state, metrics, eval_untrained)), n),
                {"next_iteration": stop})
        now = time.time()
        if first_done is None:
            first_done, first_stop, window = now, stop, (now, stop)
        if now - last_print >= print_every_s or stop == total:
            latest = jax.device_get(jax.tree.map(lambda m: m[:n, stop - 1],
                                                 place.gather(metrics)))
            say(f"{label}: iteration {stop}/{total}, {trainer.env_steps_after(stop):,} env steps "
                f"x {n} model(s), {_rate_text(trainer, n, window[1], stop, now - window[0])}, "
                f"{now - start:.0f} s elapsed"
                + _eta_text(total - stop, stop - first_stop, now - first_done)
                + _latest_text(latest))
            if log_metrics is not None:
                rate = (trainer.env_steps_after(stop) - trainer.env_steps_after(window[1])) \
                    / max(now - window[0], 1e-9)
                log_metrics(trainer.env_steps_after(stop),
                            progress_scalars(latest, n, rate if stop > window[1] else None))
            last_print, window = now, (now, stop)
        check_stop(f"{label.strip()}: training progress at iteration {stop}/{total} in "
                   f"{checkpoint}" if checkpoint is not None else
                   f"{label.strip()}: nothing (no checkpoint), stopped at iteration "
                   f"{stop}/{total}")
    end = time.time()
    first_done = end if first_done is None else first_done
    timing = {"train_seconds": end - start, "init_seconds": init_s,
              "first_call_seconds": first_done - start - init_s, "resumed_from": resumed_from,
              "env_steps_per_model": trainer.total_env_steps,
              "env_steps_per_s": ((trainer.total_env_steps - trainer.env_steps_after(first_stop))
                                  * n / (end - first_done) if total > first_stop
                                  else float("nan"))}
    result = {"policy_params": place.gather(place.map(_policy_params(trainer), state)),
              "metrics": place.gather(metrics), "eval_untrained": place.gather(eval_untrained)}
    return sharding.unpad(result, n), timing


@functools.lru_cache(maxsize=16)
def _policy_params(trainer: Trainer):
    """The models' policy parameters from a batch of trainer states (jitted, cached)."""
    return jax.jit(jax.vmap(trainer.policy_params))


def _rate_text(trainer: Trainer, n: int, begin: int, stop: int, seconds: float) -> str:
    """Aggregate env-steps/s over iterations begin ... stop - 1, or iterations/s where they
    stepped no environment (updates only); none yet on the first, compiling call."""
    if stop <= begin:
        return "first call (compiled, not timed)"
    steps = trainer.env_steps_after(stop) - trainer.env_steps_after(begin)
    if steps == 0:
        return f"updates only, {(stop - begin) / seconds:,.2f} iterations/s"
    return f"{steps * n / seconds:,.0f} env-steps/s"


def _eta_text(remaining: int, timed_iterations: int, timed_seconds: float) -> str:
    """``", ETA ..."``: the remaining iterations at the rate of the timed ones (those after the
    first, compiling call); empty when done or nothing is timed yet."""
    if remaining <= 0 or timed_iterations <= 0 or timed_seconds <= 0:
        return ""
    seconds = round(remaining * timed_seconds / timed_iterations)
    hours, rest = divmod(seconds, 3600)
    text = (f"{hours} h {rest // 60:02d} min" if hours else
            f"{rest // 60} min {rest % 60:02d} s" if rest >= 60 else f"{rest} s")
    return f", ETA {text}"


@jax.jit
def _nonfinite_flags(state, metrics, begin, stop):
    """Per model (rows) and checked leaf (columns): a state float leaf with a non-finite value,
    or a metric with an infinite value on iterations begin ... stop - 1."""
    def bad_state(x):
        return ~jnp.all(jnp.isfinite(x).reshape(x.shape[0], -1), axis=1)

    def bad_metric(rows):
        iteration = jnp.arange(rows.shape[1]).reshape((1, -1) + (1,) * (rows.ndim - 2))
        in_chunk = (iteration >= begin) & (iteration < stop)
        return jnp.any((jnp.isinf(rows) & in_chunk).reshape(rows.shape[0], -1), axis=1)

    flags = [bad_state(x) for x in jax.tree.leaves(state) if jnp.issubdtype(x.dtype, jnp.inexact)]
    flags += [bad_metric(x) for x in jax.tree.leaves(metrics)
              if jnp.issubdtype(x.dtype, jnp.inexact)]
    return jnp.stack(flags, axis=1)


def _raise_if_nonfinite(state, metrics, flags, begin: int, stop: int, keys,
                        label: str) -> None:
    """Raise FloatingPointError naming the models, keys, iterations and leaves that went
    non-finite in the chunk begin ... stop - 1 (``flags``: `_nonfinite_flags` of every model;
    ``state`` and ``metrics`` give the leaves' names and dtypes, shapes are enough)."""
    flags = np.asarray(jax.device_get(flags))[:len(keys)]
    if not flags.any():
        return
    names = [f"state{jax.tree_util.keystr(path)}" for path, x in
             jax.tree_util.tree_flatten_with_path(state)[0]
             if jnp.issubdtype(x.dtype, jnp.inexact)]
    names += [f"metrics{jax.tree_util.keystr(path)} (infinite)" for path, x in
              jax.tree_util.tree_flatten_with_path(metrics)[0]
              if jnp.issubdtype(x.dtype, jnp.inexact)]
    raw_keys = np.asarray(jax.random.key_data(keys) if jnp.issubdtype(keys.dtype,
                                                                      jax.dtypes.prng_key)
                          else keys)
    models = np.flatnonzero(flags.any(axis=1))
    lines = [f"  model {m} (key {raw_keys[m].tolist()}): "
             + ", ".join(name for name, bad in zip(names, flags[m]) if bad) for m in models]
    raise FloatingPointError(
        f"{label}: non-finite values in iterations {begin}..{stop - 1} of model(s) "
        f"{models.tolist()}:\n" + "\n".join(lines)
        + "\nthe checkpoint (if any) keeps the last good chunk; lower the learning rate or "
          "check the rewards and observations")


def progress_scalars(latest, n: int, env_steps_per_s: float | None) -> dict:
    """A progress line's metrics as ``{name: (n,) values}``: every metric leaf of the
    iteration (averaged over any axes beyond the model's, ignoring NaN, which marks "no value
    yet") and, once timed, the env-steps/s of each model."""
    out = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(latest)[0]:
        values = np.asarray(leaf, float).reshape(n, -1)
        known = ~np.isnan(values)
        counts = known.sum(axis=1)
        name = "/".join(str(getattr(k, "key", getattr(k, "idx", k))) for k in path)
        out[name] = np.where(counts > 0, np.where(known, values, 0.0).sum(axis=1)
                             / np.maximum(counts, 1), np.nan)
    if env_steps_per_s is not None:
        out["env_steps_per_s"] = np.full(n, env_steps_per_s)
    return out


def _latest_text(m) -> str:
    """The iteration's mean episode return and evaluation RMSE, where there are any."""
    parts = []
    for name, label, digits in (("episode_return", "return", 1), ("eval_rmse", "eval rmse", 4)):
        if name not in m:
            continue
        values = np.asarray(m[name])
        if not np.all(np.isnan(values)):
            parts.append(f", {label} {np.nanmean(values):.{digits}f}")
    return "".join(parts)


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


class PresetConfig:
    """Mixin for frozen config dataclasses, optionally with a ``hyper`` field (the vmappable
    values).

    ``Config.preset(name, **overrides)``: the class's ``PRESETS[name]`` settings, then
    ``overrides``; names of ``hyper`` fields go into ``hyper``. ``replace`` checks the names,
    calls `validate` (how the fields fit together), then `ranges.check_ranges` (each numeric
    field's range). ``to_dict`` / ``from_dict`` round-trip through JSON (saved with
    checkpoints).
    """

    PRESETS: dict = {}

    @classmethod
    def preset(cls, name: str = "paper", **overrides):
        if name not in cls.PRESETS:
            raise ValueError(f"unknown preset {name!r} for {cls.__name__}; choose one of "
                             f"{sorted(cls.PRESETS)}")
        return cls().replace(**{**cls.PRESETS[name], **overrides})

    @classmethod
    def _has_hyper(cls) -> bool:
        return any(f.name == "hyper" for f in dataclasses.fields(cls))

    def replace(self, **changes):
        fields = {f.name for f in dataclasses.fields(self)}
        hyper_fields = ({f.name for f in dataclasses.fields(self.hyper)} if self._has_hyper()
                        else set())
        unknown = set(changes) - fields - hyper_fields
        if unknown:
            known = f"known: {sorted(fields - {'hyper'})}"
            if hyper_fields:
                known += f", hyperparameters {sorted(hyper_fields)}"
            raise ValueError(f"unknown {type(self).__name__} settings {sorted(unknown)}; {known}")
        if hyper_fields:
            hyper_changes = {k: changes.pop(k) for k in list(changes) if k in hyper_fields}
            changes["hyper"] = changes.pop("hyper", self.hyper).replace(**hyper_changes)
        config = dataclasses.replace(self, **changes)
        config.validate()
        check_ranges(config)
        return config

    def validate(self) -> None:
        """Raise ValueError on inconsistent settings (subclasses check their own)."""

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "hyper":
                value = {h.name: np.asarray(getattr(value, h.name)).tolist()
                         for h in dataclasses.fields(value)}
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: dict):
        data = dict(data)
        hyper = {"hyper": type(cls().hyper)(**data.pop("hyper", {}))} if cls._has_hyper() else {}
        data = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**hyper, **data)


def check_positive(config, *names) -> None:
    for name in names:
        value = getattr(config, name)
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"{type(config).__name__}.{name} must be a positive integer, "
                             f"got {value!r}")

