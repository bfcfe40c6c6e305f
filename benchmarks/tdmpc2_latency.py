"""TD-MPC2 costs on this machine, part by part: env step, replay sample, plan, update, training.

``python -m benchmarks.tdmpc2_latency [--preset small|quick|paper|tiny] [--seeds 2] [--envs 25]
[--train-steps 500] [--block 10]``. The env step, the update and the training step are timed as
whole iterations of the trainer's own ``update`` (random steps, burst updates, online steps),
run with ``--block`` vector steps per iteration, its state donated and carried from call to call
as in training; the env step and the training step are per frame (a vector step is ``num_envs``
x ``action_repeat`` frames), the update per update. Figures are the median of timed repeats
after a compile call; they print with the machine (platform, CPU count, jax version). On a
shared CPU the figures are noisy: compare ratios from one run.
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import statistics
import time

import jax
import jax.numpy as jnp

from x8jax import AttitudeEnv, make_params
from x8jax.agents.host_loop import host_loop_programs
from x8jax.agents.tdmpc2 import TDMPC2Config, make_trainer, model_functions, plan
from x8jax.agents.tdmpc2.planner import initial_mean
from x8jax.agents.trainer import broadcast_hyper, empty_metrics, run_iterations


def timed(fn, *args, repeats: int = 5):
    """(compile + first call seconds, median seconds of ``repeats`` further calls)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times)


def timed_iterations(run, state, metrics, start: int, count: int, repeats: int):
    """``run`` (a donating iteration loop) over iterations start ... start + count - 1, the state
    carried from call to call: (first call seconds, median seconds of ``repeats`` more, state,
    metrics)."""
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        state, metrics = run(state, metrics, jnp.asarray(start, jnp.int32),
                             jnp.asarray(start + count, jnp.int32))
        jax.block_until_ready(metrics)
        times.append(time.perf_counter() - t0)
    return times[0], statistics.median(times[1:]), state, metrics


def machine() -> str:
    device = jax.devices()[0]
    return (f"{platform.platform()}; {os.cpu_count()} CPUs; jax {jax.__version__}; "
            f"device {device.platform} ({device.device_kind})")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="small", choices=sorted(TDMPC2Config.PRESETS))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--envs", type=int, default=25, help="episodes per seed when batched")
    parser.add_argument("--train-steps", type=int, default=500,
                        help="online frames per seed per timed training call")
    parser.add_argument("--block", type=int, default=10,
                        help="vector steps per trainer iteration (x num_envs x action_repeat "
                             "must divide the preset's budgets)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    config = TDMPC2Config.preset(args.preset, steps_per_iteration=args.block)
    env_params = make_params("nominal")
    print(f"TD-MPC2 preset {args.preset}: latent {config.latent_dim}, mlp {config.mlp_dim}, "
          f"{config.num_q} Q heads, {config.num_samples} samples x {config.iterations} "
          f"iterations, horizon {config.horizon}, batch {config.batch_size}, "
          f"{config.num_envs} env(s) x action repeat {config.action_repeat}, "
          f"{config.updates_per_step} update(s) per vector step")
    print(f"machine: {machine()}")

    trainer = make_trainer(config, env_params)
    seed, burst, online = 0, config.seed_iterations, 2 * config.seed_iterations
    frames = config.env_steps_per_iteration
    online_iterations = max(1, args.train_steps // frames)
    if online + online_iterations > trainer.num_iterations:
        raise ValueError(f"--train-steps {args.train_steps} exceed the preset's "
                         f"{config.total_steps - config.seed_steps:,} online steps")
    init, allocate, run_vmapped = host_loop_programs(trainer)
    keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
    state, _ = init(keys, broadcast_hyper(trainer.default_hyper, args.seeds))
    metrics = allocate(state)
    # Fill the buffer with the seed steps once so updates sample real transitions.
    state, metrics = run_vmapped(state, metrics, jnp.asarray(seed, jnp.int32),
                                 jnp.asarray(burst, jnp.int32))
    one_seed = jax.tree.map(lambda x: x[0], state)
    one_metrics = jax.jit(functools.partial(empty_metrics, trainer))(one_seed)

    steps = 200

    def sample_many(buffer, key):
        def one(i, total):
            window, mask = buffer.sample_sequences(jax.random.fold_in(key, i), config.batch_size,
                                                   config.horizon)
            return total + window["obs"][0].sum() + window["action"].sum() + mask.sum()
        return jax.lax.fori_loop(0, steps, one, jnp.zeros((), buffer.data["obs"].dtype))

    first, t = timed(jax.jit(sample_many), one_seed.buffer, jax.random.PRNGKey(4),
                     repeats=args.repeats)
    print(f"replay sample ({config.batch_size} x {config.horizon} steps), 1 seed: "
          f"{t / steps * 1e3:.3f} ms (first call {first:.1f} s)")

    model = model_functions(config)
    obs, _ = AttitudeEnv().reset(jax.random.PRNGKey(1), env_params)
    mean = initial_mean(config)

    def plan_one(params, obs, mean, key):
        return plan(config, model, params, obs, mean, key, explore=False)

    first, single = timed(jax.jit(plan_one), one_seed.params, obs, mean, jax.random.PRNGKey(2),
                          repeats=args.repeats)
    print(f"plan, 1 observation: {single * 1e3:.2f} ms per action (first call {first:.1f} s)")

    n = args.envs
    batch_obs = jnp.broadcast_to(obs, (args.seeds, n) + obs.shape)
    batch_mean = jnp.broadcast_to(mean, (args.seeds, n) + mean.shape)
    batch_keys = jax.random.split(jax.random.PRNGKey(3), args.seeds * n).reshape(
        args.seeds, n, -1)
    plan_batch = jax.jit(jax.vmap(jax.vmap(plan_one, in_axes=(None, 0, 0, 0)),
                                  in_axes=(0, 0, 0, 0)))
    first, batched = timed(plan_batch, state.params, batch_obs, batch_mean, batch_keys,
                           repeats=args.repeats)
    print(f"plan, {args.seeds} seeds x {n} envs: {batched * 1e3:.1f} ms per batched step = "
          f"{batched / (args.seeds * n) * 1e3:.2f} ms per action (first call {first:.1f} s)")

    # The trainer's iterations; the first call of each program compiles every phase.
    run_single = jax.jit(functools.partial(run_iterations, trainer), donate_argnums=(0, 1))
    programs = {"1 seed": [run_single, one_seed, one_metrics],
                f"{args.seeds} seeds vmapped": [run_vmapped, state, metrics]}
    # (part, first iteration, iterations per call, repeats, what one iteration holds)
    parts = (("env step (random action, stored)", seed, -(-steps // args.block), args.repeats,
              frames, "frame"),
             ("update", burst, 1, args.repeats, args.block * config.updates_per_step, "update"),
             ("training (plan + env step + update)", online, online_iterations,
              max(1, args.repeats // 2), frames, "frame"))
    for part, start, count, repeats, per_iteration, unit in parts:
        for label, program in programs.items():
            first, t, program[1], program[2] = timed_iterations(*program, start, count, repeats)
            per_step = t / (count * per_iteration)
            line = (f"{part}, {label}: {per_step * 1e3:.3f} ms per {unit} (first call "
                    f"{first:.1f} s)")
            if start == online:
                hours = config.total_steps * per_step / 3600
                seeds = 1 if label == "1 seed" else args.seeds
                line += (f" = {seeds / per_step:,.1f} env-steps/s aggregate, "
                         f"{per_step * 1000:.1f} s per 1,000 steps; {config.total_steps:,} "
                         f"steps would take {hours:.2f} h")
            print(line)


if __name__ == "__main__":
    main()
