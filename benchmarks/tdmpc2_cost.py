"""XLA's cost analysis of TD-MPC2's compiled training step, per env step, and a GPU projection.

``python -m benchmarks.tdmpc2_cost [--presets paper,fast] [--seeds 5] [--out FILE.json]
[--tf32-tflops 495 --tf32-fraction 0.3] [--fp32-tflops 67 --fp32-fraction 0.5]
[--hbm-tbs 3.35 --hbm-fraction 0.5] [--launch-us 5]``.

XLA counts the body of a loop once, whatever its trip count, so a whole compiled iteration (a
scan over steps, each with a scan over MPPI iterations) under-reports its cost. This script
therefore compiles the loop-free parts of one online vector step of one seed and adds them up
with their trip counts: ``num_envs`` plans (batched; the first MPPI iteration inside the plan,
each further one compiled on its own), one vector step of the environment with its replay
write, and ``updates_per_step`` updates. Per env step is that over ``num_envs x
action_repeat``. The whole run adds the seed phase's environment steps and the burst's updates.
The replay is cut short for the analysis (`ANALYSED_REPLAY_STEPS`).

The projection for one H100 (SXM: dense TF32 tensor 495 TFLOP/s, FP32 67 TFLOP/s, HBM3 3.35
TB/s) takes a sustained fraction of each peak (the flags) for a compute and a memory time, and
adds a launch time: the compiled parts' top-level ops (about one GPU kernel each), counted with
the same trip counts, at ``--launch-us`` each; vmapped seeds share their kernels. It reports the
largest. Caveats: the figures are those of the compilation on the machine it runs on (on a CPU,
XLA fuses less than on a GPU, so bytes and op counts over-count a GPU's), and the launch time
is an assumption: ``benchmarks/gpu_tdmpc2.sh`` measures the real rate on a GPU.
"""

from __future__ import annotations

import argparse
import json
import re

import jax
import jax.numpy as jnp

from benchmarks.tdmpc2_latency import machine
from x8jax import AttitudeEnv, make_params
from x8jax.agents.tdmpc2 import TDMPC2Config, model_functions
from x8jax.agents.tdmpc2.planner import mppi_iteration, plan, prior_sequences
from x8jax.agents.tdmpc2.train import env_step, init_state, learn, make_optimizers
from x8jax.task.env import ACTION_SIZE

# XLA:CPU's analysis counts a replay write or gather as touching the whole ring, while the
# traffic is the rows touched (a GPU writes one row in place); the replay's size changes no
# FLOPs. The analysis therefore runs with a ring this short, a few MB at most.
ANALYSED_REPLAY_STEPS = 1000


# Instructions of a compiled module that launch no work of their own.
BOOKKEEPING = ("parameter", "constant", "get-tuple-element", "tuple", "bitcast")


def top_level_ops(hlo_text: str) -> int:
    """Instructions of the compiled module's entry computation that do work (fusions, dots,
    copies, sorts, loops, ...): on a GPU each is about one kernel launch (a loop counts once)."""
    entry = hlo_text[hlo_text.index("\nENTRY"):].split("\n}")[0]
    ops = re.findall(r"= \S+ ([a-z][\w-]*)\(", entry)
    return sum(op not in BOOKKEEPING for op in ops)


def xla_cost(fn, *args) -> dict:
    """FLOPs and bytes accessed of ``jax.jit(fn)(*args)`` as XLA's compiled cost analysis
    reports them, and its `top_level_ops` (args may be abstract shapes)."""
    compiled = jax.jit(fn).lower(*args).compile()
    analysis = compiled.cost_analysis()
    analysis = analysis[0] if isinstance(analysis, (list, tuple)) else analysis
    return {"flops": float(analysis.get("flops", 0.0)),
            "bytes": float(analysis.get("bytes accessed", 0.0)),
            "ops": float(top_level_ops(compiled.as_text()))}


def step_costs(config: TDMPC2Config) -> dict:
    """Costs of one online vector step's parts for one seed, and their totals, with the replay
    cut to `ANALYSED_REPLAY_STEPS` vector steps (see there)."""
    config = config.replace(buffer_size=ANALYSED_REPLAY_STEPS * config.num_envs)
    env, env_params = AttitudeEnv(), make_params("nominal")
    optimizers = make_optimizers(config)
    model = model_functions(config)
    key = jax.random.PRNGKey(0)
    state = jax.eval_shape(lambda k: init_state(config, optimizers, env, env_params, k), key)
    keys = jax.ShapeDtypeStruct((config.num_envs,) + key.shape, key.dtype)
    one_iteration = config.replace(iterations=1)

    def plans(params, obs, mean, k):
        return jax.vmap(lambda o, m, kk: plan(one_iteration, model, params, o, m, kk, True))(
            obs, mean, k)

    def refits(params, obs, mean, k):
        def one(o, m, kk):
            z = model.encode(params, o)
            prior = prior_sequences(config, model, params, z, kk)
            return mppi_iteration(config, model, params, z, prior, m, jnp.ones_like(m), kk)
        return jax.vmap(one)(obs, mean, k)

    def prior_only(params, obs, mean, k):  # what `refits` adds besides the refit itself
        def one(o, kk):
            return prior_sequences(config, model, params, model.encode(params, o), kk)
        return jax.vmap(one)(obs, k)

    plan_args = (state.params, state.obs, state.plan_mean, keys)
    plan_first = xla_cost(plans, *plan_args)
    refit = xla_cost(refits, *plan_args)
    refit = {k: refit[k] - v for k, v in xla_cost(prior_only, *plan_args).items()}
    planning = {k: plan_first[k] + (config.iterations - 1) * refit[k] for k in plan_first}
    actions = jax.ShapeDtypeStruct((config.num_envs, ACTION_SIZE), state.obs.dtype)
    def vector_env_step(s, a, k):  # what it changes (a pass-through would count as traffic)
        s = env_step(config, env, env_params, s, a, s.plan_mean, k)[0]
        return s.buffer, s.env_state, s.obs, s.plan_mean, s.episodes

    stepping = xla_cost(vector_env_step, state, actions, key)
    # The held frames are a scan, counted once: scale its cost by the repeat.
    stepping = {k: config.action_repeat * v for k, v in stepping.items()}
    def update_only(s, k):
        s = learn(config, optimizers, s, k)[0]
        return s.params, s.target_q, s.model_opt_state, s.policy_opt_state, s.scale

    update = xla_cost(update_only, state, key)
    vector_step = {k: planning[k] + stepping[k] + config.updates_per_step * update[k]
                   for k in update}
    frames = config.num_envs * config.action_repeat
    seed_vector_steps = config.seed_steps // frames
    online_vector_steps = (config.total_steps - config.seed_steps) // frames
    run = {k: (online_vector_steps * vector_step[k] + seed_vector_steps * stepping[k]
               + seed_vector_steps * config.updates_per_step * update[k]) for k in update}
    return {"plan (all envs)": planning, "env vector step": stepping, "update": update,
            "vector step": vector_step,
            "per env step": {k: v / frames for k, v in vector_step.items()},
            "run, 1 seed": run}


def projection(run: dict, seeds: int, args) -> dict:
    """Seconds for ``seeds`` seeds on one H100 under each assumed sustained throughput, and
    with every top-level op costing ``launch_us`` (vmapped seeds share their kernels)."""
    flops, traffic = seeds * run["flops"], seeds * run["bytes"]
    return {"tf32 compute": flops / (args.tf32_fraction * args.tf32_tflops * 1e12),
            "fp32 compute": flops / (args.fp32_fraction * args.fp32_tflops * 1e12),
            "hbm traffic": traffic / (args.hbm_fraction * args.hbm_tbs * 1e12),
            "kernel launches": run["ops"] * args.launch_us * 1e-6}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", default="paper,fast")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--tf32-tflops", type=float, default=495.0)
    parser.add_argument("--tf32-fraction", type=float, default=0.3)
    parser.add_argument("--fp32-tflops", type=float, default=67.0)
    parser.add_argument("--fp32-fraction", type=float, default=0.5)
    parser.add_argument("--hbm-tbs", type=float, default=3.35)
    parser.add_argument("--hbm-fraction", type=float, default=0.5)
    parser.add_argument("--launch-us", type=float, default=5.0,
                        help="assumed microseconds per top-level op (kernel) on the GPU")
    parser.add_argument("--out", help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    print(f"machine: {machine()}")
    record = {"machine": machine(), "assumptions": vars(args), "presets": {}}
    for name in args.presets.split(","):
        config = TDMPC2Config.preset(name)
        costs = step_costs(config)
        seconds = projection(costs["run, 1 seed"], args.seeds, args)
        record["presets"][name] = {"costs": costs, "projection_seconds": seconds}
        print(f"\n{name}: {config.num_envs} env(s) x action repeat {config.action_repeat}, "
              f"{config.updates_per_step} update(s) per vector step, {config.num_samples} "
              f"samples x {config.iterations} MPPI iterations, batch {config.batch_size}")
        for part, cost in costs.items():
            print(f"  {part:16s} {cost['flops'] / 1e9:16,.4f} GFLOP "
                  f"{cost['bytes'] / 1e9:14,.4f} GB {cost['ops']:12,.0f} ops")
        bound = max(seconds, key=lambda k: seconds[k] if k != "fp32 compute" else 0.0)
        print(f"  {args.seeds} seeds x {config.total_steps:,} steps on one H100: "
              + ", ".join(f"{k} {v / 3600:.3g} h" for k, v in seconds.items())
              + f"; with TF32 the {bound} bound dominates")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(record, f, indent=1)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
