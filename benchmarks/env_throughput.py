"""Env-steps/s of AttitudeEnv.step (auto-reset included: the default ``auto_reset="rows"`` and
``"select"``) and step_env (no reset) side by side, per scenario and batch size, against a
bare JSBSim loop measured in the same run.

Usage: ``python -m benchmarks.env_throughput [--batches 1,64,1024,8192] [--steps 2000]
[--scenarios nominal,turbulence:severe,gusts:severe] [--jsbsim-steps 20000]``.
Each configuration runs ``steps`` steps of ``batch`` vmapped envs inside one ``lax.scan`` with
uniform random actions, once to compile and then best of ``--repeats`` rounds, the columns timed
in turns; JSBSim runs our generated X8 in
one process, ``run()`` only and env-like (commands written, observation read), as
`validation.speed` does. Prints a table and the machine; ``--jsbsim-steps 0`` skips JSBSim.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp

from x8jax import AttitudeEnv, make_params

# column -> (AttitudeEnv's auto_reset, the method stepped)
VARIANTS = {"step": ("rows", "step"), "step select": ("select", "step"),
            "step_env": ("rows", "step_env")}


def machine() -> str:
    device = jax.devices()[0]
    return (f"{platform.node()} | {platform.processor() or platform.machine()} | "
            f"{os.cpu_count()} CPUs | jax {jax.__version__} | device {device.platform}: "
            f"{device.device_kind}")


def make_run(env, params, batch: int, steps: int, step_function: str = "step"):
    """A jitted ``run(key) -> total reward`` of ``steps`` random-action steps of ``batch``
    envs through ``env.step`` or ``env.step_env`` (no reset: episodes run past their end)."""
    if step_function not in ("step", "step_env"):
        raise ValueError(f"unknown step function {step_function!r}; choose step or step_env")
    step = getattr(env, step_function)

    def run(key):
        keys = jax.random.split(key, batch)
        _, states = jax.vmap(env.reset, in_axes=(0, None))(keys, params)

        def body(carry, step_key):
            states, total = carry
            k_action, k_env = jax.random.split(step_key)
            actions = jax.random.uniform(k_action, (batch, 2), minval=-1.0, maxval=1.0)
            _, states, rewards, _, _, _ = jax.vmap(step, in_axes=(0, 0, 0, None))(
                jax.random.split(k_env, batch), states, actions, params)
            return (states, total + rewards.sum()), None

        (_, total), _ = jax.lax.scan(body, (states, jnp.zeros(())), jax.random.split(key, steps))
        return total

    return jax.jit(run)


def measure(params, batch: int, steps: int, repeats: int = 3) -> dict:
    """Env-steps/s of every `VARIANTS` column: each compiled once, then timed in turns
    (``repeats`` rounds, best of each), so a busy machine slows all columns alike."""
    runs = {}
    for variant, (auto_reset, step_function) in VARIANTS.items():
        runs[variant] = make_run(AttitudeEnv(auto_reset), params, batch, steps, step_function)
        runs[variant](jax.random.PRNGKey(0)).block_until_ready()  # compile
    best = dict.fromkeys(runs, float("inf"))
    for i in range(repeats):
        for variant, run in runs.items():
            t0 = time.perf_counter()
            run(jax.random.PRNGKey(i + 1)).block_until_ready()
            best[variant] = min(best[variant], time.perf_counter() - t0)
    return {variant: batch * steps / seconds for variant, seconds in best.items()}


def parse_scenarios(text: str) -> dict:
    """``"nominal,turbulence:severe"`` -> {name: EnvParams}."""
    settings = {}
    for item in text.split(","):
        scenario, _, level = item.partition(":")
        settings[item] = make_params(scenario, level or "off")
    return settings


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", default="1,64,1024,8192")
    parser.add_argument("--steps", type=int, default=2000, help="steps per timed scan")
    parser.add_argument("--scenarios", default="nominal,turbulence:severe,gusts:severe")
    parser.add_argument("--jsbsim-steps", type=int, default=20_000,
                        help="JSBSim frames per timed loop (0: skip JSBSim)")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (best of)")
    args = parser.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",")]
    settings = parse_scenarios(args.scenarios)
    print(f"machine: {machine()}")
    jsbsim = None
    if args.jsbsim_steps > 0:
        from validation.speed import jsbsim_steps_per_second
        jsbsim = jsbsim_steps_per_second(make_params("nominal").x8, args.jsbsim_steps)
        print(f"JSBSim, one process, no wind: {jsbsim['run_only']:,.0f} run()/s, "
              f"{jsbsim['env_like']:,.0f} env-like steps/s")
    ratio_head = " | step / JSBSim run()" if jsbsim else ""
    print(f"{'scenario':>20} | {'batch':>6} | " + " | ".join(f"{v:>12}" for v in VARIANTS)
          + f" | step / step_env | select / step_env{ratio_head}   (env-steps/s)")
    for batch in batches:
        steps = max(50, min(args.steps, 4_000_000 // batch))
        for name, params in settings.items():
            rates = measure(params, batch, steps, args.repeats)
            ratio = (f" | {rates['step'] / jsbsim['run_only']:>18,.1f}x" if jsbsim
                     else "")
            print(f"{name:>20} | {batch:>6} | " + " | ".join(f"{r:>12,.0f}" for r in
                                                              rates.values())
                  + f" | {rates['step'] / rates['step_env']:>15.2f} | "
                  f"{rates['step select'] / rates['step_env']:>17.2f}{ratio}", flush=True)


if __name__ == "__main__":
    main()
