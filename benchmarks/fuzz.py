"""Fuzz the environment: random-action steps over every scenario and level, mixes included.

Usage: ``python -m benchmarks.fuzz [--steps 100000000] [--batch 1024] [--max-steps N]
[--all-switches] [--auto-reset rows|select]``.
Every setting of `SETTINGS` runs ``steps / len(SETTINGS)`` env steps of `AttitudeEnv.step`
(auto-reset included) with actions uniform in [-1, 1]^2, a new action every step. Settings that
compile to the same program (the same static switches) run as one vmapped batch;
``--all-switches`` turns turbulence and gusts on everywhere (zero where a setting has none: the
same flight to float rounding), so one program runs all, compiled once (the tests' version).
Per setting it counts the steps with a non-finite value anywhere (observation, the finished
episode's last observation, reward, any float leaf of the state: must be 0), the episodes and
those ended out of bounds, and the largest body rates |p|, |q|, |r| seen.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from x8jax import LEVELS, AttitudeEnv, make_params
from x8jax.agents.trainer import stack_trees
from x8jax.task.auto_reset import AUTO_RESETS

SETTINGS = (("nominal", "off"),
            *((scenario, level) for scenario in ("wind", "turbulence", "gusts")
              for level in LEVELS[1:]),
            ("turbulence_mix", "off"), ("gusts_mix", "off"))
COUNTS = ("steps", "nonfinite_steps", "episodes", "out_of_bounds_episodes")


def fuzz_program(env: AttitudeEnv, batch: int, steps: int):
    """Jitted ``(params, states, keys) -> (states, counts, worst rates)``: ``steps`` random
    steps of ``batch`` envs for each setting of the stacked EnvParams (one key each)."""
    def one_setting(params, states, key):
        def body(carry, step_key):
            states, counts, worst = carry
            k_action, k_env = jax.random.split(step_key)
            actions = jax.random.uniform(k_action, (batch, 2), minval=-1.0, maxval=1.0)
            obs, states, reward, _, truncated, info = jax.vmap(
                env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_env, batch), states,
                                                  actions, params)
            finite = (jnp.all(jnp.isfinite(obs), axis=1)
                      & jnp.all(jnp.isfinite(info["final_obs"]), axis=1) & jnp.isfinite(reward))
            for leaf in jax.tree.leaves(states):
                if jnp.issubdtype(leaf.dtype, jnp.inexact):
                    finite &= jnp.all(jnp.isfinite(leaf.reshape(batch, -1)), axis=1)
            counts = counts + jnp.stack([batch, (~finite).sum(), truncated.sum(),
                                         info["out_of_bounds"].sum()]).astype(counts.dtype)
            rates = jnp.abs(info["final_obs"][:, 3:6])
            worst = jnp.maximum(worst, jnp.max(jnp.where(jnp.isfinite(rates), rates, 0.0),
                                               axis=0))
            return (states, counts, worst), None

        start = (states, jnp.zeros(len(COUNTS), jnp.int32),
                 jnp.zeros(3, states.last_action.dtype))
        return jax.lax.scan(body, start, jax.random.split(key, steps))[0]

    return jax.jit(jax.vmap(one_setting))


def group_settings(max_steps: int | None, all_switches: bool = False) -> dict:
    """The settings as EnvParams, grouped by static switches (one compiled program each)."""
    groups = {}
    for scenario, level in SETTINGS:
        params = make_params(scenario, level,
                             **({} if max_steps is None else {"max_steps": max_steps}))
        if all_switches:
            params = params.replace(turbulence=True, gusts=True)
        groups.setdefault(params.switches, []).append(((scenario, level), params))
    return groups


def fuzz(total_steps: int, batch: int = 1024, key=None, max_steps: int | None = None,
         chunk: int = 2000, all_switches: bool = False, auto_reset: str = "rows") -> dict:
    """``{(scenario, level): {counts..., "worst_rates"}}`` after about ``total_steps`` random
    env steps spread evenly over `SETTINGS` (at least one step per env, rounded up to calls of
    equal length, at most ``chunk`` steps each) of ``AttitudeEnv(auto_reset)``."""
    env, key = AttitudeEnv(auto_reset), jax.random.PRNGKey(0) if key is None else key
    steps_per_env = max(1, -(-total_steps // (len(SETTINGS) * batch)))
    calls = -(-steps_per_env // chunk)
    steps = -(-steps_per_env // calls)  # every call the same length: one compile
    results = {}
    for group in group_settings(max_steps, all_switches).values():
        names, params = [n for n, _ in group], stack_trees([p for _, p in group])
        key, k_reset = jax.random.split(key)
        reset_keys = jax.random.split(k_reset, (len(names), batch))
        _, states = jax.jit(jax.vmap(jax.vmap(env.reset, in_axes=(0, None))))(reset_keys, params)
        totals, worst = np.zeros((len(names), len(COUNTS)), np.int64), np.zeros((len(names), 3))
        run = fuzz_program(env, batch, steps)
        for _ in range(calls):
            key, k_run = jax.random.split(key)
            states, counts, rates = run(params, states, jax.random.split(k_run, len(names)))
            totals += np.asarray(counts)
            worst = np.maximum(worst, np.asarray(rates))
        for i, name in enumerate(names):
            results[name] = {**dict(zip(COUNTS, totals[i].tolist())),
                             "worst_rates": worst[i].tolist()}
    return results


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=float, default=1e8, help="env steps over all settings")
    parser.add_argument("--batch", type=int, default=1024, help="envs per setting")
    parser.add_argument("--max-steps", type=int, default=None,
                        help="episode length (default: the scenarios' 2000)")
    parser.add_argument("--all-switches", action="store_true",
                        help="one program for all settings (turbulence and gusts switched on)")
    parser.add_argument("--auto-reset", default="rows", choices=AUTO_RESETS,
                        help="AttitudeEnv's auto_reset")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    results = fuzz(int(args.steps), args.batch, max_steps=args.max_steps,
                   all_switches=args.all_switches, auto_reset=args.auto_reset)
    seconds = time.perf_counter() - start
    print(f"{'setting':>26} | {'steps':>12} | {'non-finite':>10} | {'episodes':>9} | "
          f"{'out of bounds':>13} | worst |p| |q| |r| [rad/s]")
    for (scenario, level), r in results.items():
        print(f"{scenario + ' ' + level:>26} | {r['steps']:>12,} | {r['nonfinite_steps']:>10} | "
              f"{r['episodes']:>9,} | {r['out_of_bounds_episodes']:>13,} | "
              + " ".join(f"{x:6.2f}" for x in r["worst_rates"]))
    total = sum(r["steps"] for r in results.values())
    bad = sum(r["nonfinite_steps"] for r in results.values())
    print(f"{total:,} steps in {seconds:.0f} s ({total / seconds:,.0f} steps/s, compiling "
          f"included): {bad} non-finite")


if __name__ == "__main__":
    main()
