"""The chunked host loop that trains any `Trainer`: progress lines, resume from a checkpoint,
placement over devices, and the check after every chunk that no value went non-finite.

`run_training` runs the trainer's own while loop (`trainer.run_iterations`) a few iterations per
call, so its result has the same bits as one uninterrupted run however it is chunked.
"""

from __future__ import annotations

import functools
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from x8jax.agents import sharding
from x8jax.agents.interrupt import check_stop
from x8jax.agents.resume import load_progress, save_progress
from x8jax.agents.trainer import Trainer, broadcast_hyper, empty_metrics, run_iterations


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
