"""TD-MPC2 costs on this machine, part by part: env step, replay sample, plan, update, training.

``python -m benchmarks.tdmpc2_latency [--preset small|quick|paper|tiny] [--seeds 2] [--envs 25]
[--train-steps 500]``. Figures are the median of timed repeats after a compile call; they
print with the machine (platform, CPU count, jax version). On a shared CPU the figures are
noisy: compare ratios from one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import jax
import jax.numpy as jnp

from x8jax import AttitudeEnv, make_params
from x8jax.agents.tdmpc2 import get_config, make_phases, model_functions, plan
from x8jax.agents.tdmpc2.planner import initial_mean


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


def machine() -> str:
    device = jax.devices()[0]
    return (f"{platform.platform()}; {os.cpu_count()} CPUs; jax {jax.__version__}; "
            f"device {device.platform} ({device.device_kind})")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="small")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--envs", type=int, default=25, help="episodes per seed when batched")
    parser.add_argument("--train-steps", type=int, default=500,
                        help="online steps per timed training chunk")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    config = get_config(args.preset)
    env_params = make_params("nominal")
    print(f"TD-MPC2 preset {args.preset}: latent {config.latent_dim}, mlp {config.mlp_dim}, "
          f"{config.num_q} Q heads, {config.num_samples} samples x {config.iterations} "
          f"iterations, horizon {config.horizon}, batch {config.batch_size}")
    print(f"machine: {machine()}")

    phases = make_phases(config)
    keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
    state = jax.jit(jax.vmap(phases.init, in_axes=(0, None)))(keys, env_params)
    # Fill the buffer with seed-step data once so updates sample real transitions.
    collect = jax.vmap(phases.collect_seed, in_axes=(0, None, None))
    state, _ = jax.jit(collect)(state, env_params, config.seed_steps)
    one_seed = jax.tree.map(lambda x: x[0], state)

    steps = 200
    for label, fn, s in (("1 seed", jax.jit(phases.collect_seed), one_seed),
                         (f"{args.seeds} seeds vmapped", jax.jit(collect), state)):
        first, t = timed(fn, s, env_params, steps, repeats=args.repeats)
        print(f"env step (random action, stored), {label}: {t / steps * 1e3:.3f} ms per step "
              f"(first call {first:.1f} s)")

    def sample_many(buffer, key):
        def one(i, total):
            batch = buffer.sample(jax.random.fold_in(key, i), config.batch_size, config.horizon)
            return total + batch.obs.sum() + batch.action.sum() + batch.mask.sum()
        return jax.lax.fori_loop(0, steps, one, jnp.zeros((), buffer.obs.dtype))

    first, t = timed(jax.jit(sample_many), one_seed.buffer, jax.random.PRNGKey(4),
                     repeats=args.repeats)
    print(f"replay sample ({config.batch_size} x {config.horizon} steps), 1 seed: "
          f"{t / steps * 1e3:.3f} ms (first call {first:.1f} s)")

    model = model_functions(config)
    obs, _ = AttitudeEnv().reset(jax.random.PRNGKey(1), env_params)
    mean = initial_mean(config)

    def plan_one(params, obs, mean, key):
        return plan(config, model, params, obs, mean, key, explore=False)

    plan_single = jax.jit(plan_one)
    first, single = timed(plan_single, one_seed.params, obs, mean, jax.random.PRNGKey(2),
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

    updates = 10
    update_single = jax.jit(phases.seed_updates)
    first, t = timed(update_single, one_seed, env_params, updates, repeats=args.repeats)
    print(f"update, 1 seed: {t / updates * 1e3:.1f} ms per update (first call {first:.1f} s)")
    update_vmapped = jax.jit(jax.vmap(phases.seed_updates, in_axes=(0, None, None)))
    first, t = timed(update_vmapped, state, env_params, updates, repeats=args.repeats)
    print(f"update, {args.seeds} seeds vmapped: {t / updates * 1e3:.1f} ms per update step "
          f"(first call {first:.1f} s)")

    online = jax.jit(jax.vmap(phases.online, in_axes=(0, None, None)))
    n = args.train_steps
    first, t = timed(online, state, env_params, n, repeats=max(1, args.repeats // 2))
    per_step = t / n
    hours = config.total_steps * per_step / 3600
    print(f"training (plan + env step + update), {args.seeds} seeds vmapped: "
          f"{per_step * 1e3:.1f} ms per step = {args.seeds / per_step:,.1f} env-steps/s "
          f"aggregate, {per_step * 1000:.1f} s per 1,000 steps; {config.total_steps:,} steps "
          f"would take {hours:.2f} h (first call {first:.1f} s)")

if __name__ == "__main__":
    main()
