"""Where a TD-MPC2 training step's time goes: each part compiled and timed on its own.

``python -m benchmarks.tdmpc2_profile [--preset fast] [--seeds 2] [--steps 40] [--eval-steps 400]
[--set KEY=VALUE ...]``. From a state whose replay holds the preset's seed phase (random
actions), it times, vmapped over the seeds as training runs them, ``--steps`` repetitions of:

- acting: what an online vector step acts with (`train.collect_actions`): one exploring MPPI
  plan per environment, or with ``collect_with=prior`` a sample of the policy prior;
- the environment: one vector step, every environment holding its action ``action_repeat``
  frames, its transitions stored;
- the replay: one sampled batch of windows (``config.window`` steps each);
- the updates: one world-model, Q and policy-prior update (its batch sample included);

and the evaluation planner flying one target for ``--eval-steps`` steps, scaled to the
protocol's 25 targets x 2000 steps of one reference set. Each part's first call compiles (its
seconds are printed); the second is timed. An online vector step is acting + environment +
``updates_per_step`` x updates, so the table gives each part's share of it.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp

from benchmarks.tdmpc2_latency import machine
from benchmarks.tdmpc2_train import set_overrides
from x8jax import AttitudeEnv, fixed_target, make_params, targets_rad
from x8jax.agents import registry
from x8jax.agents.tdmpc2 import world_model as wm
from x8jax.agents.tdmpc2.planner import evaluation_policy
from x8jax.agents.tdmpc2.train import (collect_actions, env_step, init_state, learn,
                                       make_optimizers, sample_batch)
from x8jax.task.env import ACTION_SIZE
from x8jax.task.evaluate import rollout_episode

ALGORITHM = registry.get("tdmpc2")


def timed(function, *args):
    """(compile seconds, run seconds) of ``jax.jit(function)(*args)``: first call, second."""
    compiled = jax.jit(function)
    start = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    first = time.perf_counter() - start
    start = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    run = time.perf_counter() - start
    return first - run, run


def seeded_state(config, env, env_params, optimizers, key):
    """One seed's training state after the seed phase's random vector steps."""
    state = init_state(config, optimizers, env, env_params, key)

    def random_step(state, k):
        k_action, k_env = jax.random.split(k)
        action = jax.random.uniform(k_action, (config.num_envs, ACTION_SIZE), state.obs.dtype,
                                    -1.0, 1.0)
        return env_step(config, env, env_params, state, action, state.plan_mean, k_env)[0], None

    steps = config.seed_steps // (config.num_envs * config.action_repeat)
    return jax.lax.scan(random_step, state, jax.random.split(key, steps))[0]


def parts(config, env, env_params, optimizers):
    """``{name: body(state, key) -> (state, output)}``: one repetition of each training part."""
    model = wm.model_functions(config)

    def acting(state, key):
        return state, collect_actions(config, model, state, key)[0].sum()

    def environment(state, key):
        action = jnp.zeros((config.num_envs, ACTION_SIZE), state.obs.dtype)
        state, frames = env_step(config, env, env_params, state, action, state.plan_mean, key)
        return state, frames["reward"].sum()

    def replay(state, key):
        return state, sample_batch(state.buffer, key, config).reward.sum()

    def updates(state, key):
        state, losses = learn(config, optimizers, state, key)
        return state, losses["model_loss"]

    return {"acting": acting, "environment": environment, "replay": replay,
            "updates": updates}


def repeated(body, steps: int):
    """``body`` ``steps`` times over one seed's state, vmapped over seeds."""
    def one_seed(state, key):
        return jax.lax.scan(body, state, jax.random.split(key, steps))[1].sum()
    return jax.vmap(one_seed)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="fast", choices=sorted(ALGORITHM.config_type.PRESETS))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=40, help="repetitions of each part")
    parser.add_argument("--eval-steps", type=int, default=400,
                        help="steps of the one evaluation episode timed")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        dest="settings", help="override a config field (repeatable)")
    args = parser.parse_args(argv)
    config = ALGORITHM.config(args.preset,
                              **set_overrides(parser, ALGORITHM.config(args.preset), args.settings))
    env, env_params = AttitudeEnv(), make_params("nominal")
    optimizers = make_optimizers(config)
    print(f"TD-MPC2 {args.preset}: {args.seeds} seed(s) vmapped, {config.num_envs} env(s), "
          f"action repeat {config.action_repeat}, {config.updates_per_step} update(s) per "
          f"vector step; {machine()}; load average {os.getloadavg()[0]:.1f}", flush=True)
    keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
    start = time.perf_counter()
    states = jax.block_until_ready(jax.jit(jax.vmap(
        lambda k: seeded_state(config, env, env_params, optimizers, k)))(keys))
    print(f"seed phase ({config.seed_steps:,} frames per seed): {time.perf_counter() - start:.1f} s"
          " with its compilation", flush=True)
    ms = {}
    for name, body in parts(config, env, env_params, optimizers).items():
        compile_s, run_s = timed(repeated(body, args.steps), states, keys)
        ms[name] = 1000 * run_s / args.steps
        print(f"{name}: {ms[name]:.2f} ms per repetition ({args.seeds} seeds), compile "
              f"{compile_s:.1f} s", flush=True)
    step_ms = ms["acting"] + ms["environment"] + config.updates_per_step * ms["updates"]
    frames = config.num_envs * config.action_repeat
    print(f"\nonline vector step = acting + environment + {config.updates_per_step} x updates "
          f"= {step_ms:.2f} ms for {frames} frames per seed: "
          f"{1000 * frames * args.seeds / step_ms:,.0f} env-steps/s over {args.seeds} seeds")
    print("| part | ms per vector step | share |\n|---|---|---|")
    for name, count in (("acting", 1), ("environment", 1), ("updates", config.updates_per_step)):
        print(f"| {name}{f' x {count}' if count > 1 else ''} | {count * ms[name]:.2f} | "
              f"{100 * count * ms[name] / step_ms:.0f} % |")
    print(f"| of which the replay's sample, inside each update | {ms['replay']:.2f} | "
          f"{100 * config.updates_per_step * ms['replay'] / step_ms:.0f} % |")
    policy = evaluation_policy(config)
    target = jnp.asarray(targets_rad("easy")[0])
    fly = jax.vmap(lambda p, k: rollout_episode(policy, p, fixed_target(env_params, target), k,
                                                args.eval_steps)[1].attitude.sum())
    compile_s, run_s = timed(fly, states.params, keys)
    protocol_s = run_s * 25 * 2000 / args.eval_steps
    print(f"\nevaluation planner: {1000 * run_s / args.eval_steps:.2f} ms per step ({args.seeds} "
          f"seeds), compile {compile_s:.1f} s: about {protocol_s:.0f} s per reference set of 25 "
          f"targets x 2000 steps")


if __name__ == "__main__":
    main()
