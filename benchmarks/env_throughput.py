"""Env-steps/s of AttitudeEnv.step (auto-reset included) for batches of environments.

Usage: ``python -m benchmarks.env_throughput [--batches 1,64,1024,8192] [--steps 2000]``.
Each configuration runs ``steps`` steps of ``batch`` vmapped envs inside one ``lax.scan`` with
uniform random actions, once to compile and then timed; prints a table and the machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp

from x8jax import AttitudeEnv, make_params


def machine() -> str:
    device = jax.devices()[0]
    return (f"{platform.node()} | {platform.processor() or platform.machine()} | "
            f"{os.cpu_count()} CPUs | jax {jax.__version__} | device {device.platform}: "
            f"{device.device_kind}")


def make_run(env, params, batch: int, steps: int):
    def run(key):
        keys = jax.random.split(key, batch)
        _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

        def body(carry, step_key):
            states, total = carry
            k_action, k_env = jax.random.split(step_key)
            actions = jax.random.uniform(k_action, (batch, 2), minval=-1.0, maxval=1.0)
            _, states, rewards, _, _, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, batch), states, actions, params)
            return (states, total + rewards.sum()), None

        (_, total), _ = jax.lax.scan(body, (states, 0.0), jax.random.split(key, steps))
        return total

    return jax.jit(run)


def measure(params, batch: int, steps: int, repeats: int = 3) -> float:
    run = make_run(AttitudeEnv(), params, batch, steps)
    key = jax.random.PRNGKey(0)
    run(key).block_until_ready()  # compile
    best = float("inf")
    for i in range(repeats):
        t0 = time.perf_counter()
        run(jax.random.PRNGKey(i + 1)).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return batch * steps / best


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", default="1,64,1024,8192")
    parser.add_argument("--steps", type=int, default=2000, help="steps per timed scan")
    args = parser.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    settings = {"no wind": make_params("nominal"),
                "severe turbulence": make_params("turbulence", "severe")}
    print(f"machine: {machine()}")
    print(f"{'batch':>6} | " + " | ".join(f"{name:>20}" for name in settings) + "   (env-steps/s)")
    for batch in batches:
        steps = max(50, min(args.steps, 4_000_000 // batch))
        rates = [measure(p, batch, steps) for p in settings.values()]
        print(f"{batch:>6} | " + " | ".join(f"{r:>20,.0f}" for r in rates), flush=True)


if __name__ == "__main__":
    main()
