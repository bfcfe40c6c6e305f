"""Training env-steps/s of PPO and SAC, updates included: one seed against several vmapped.

Usage: ``python -m benchmarks.train_throughput [--algos ppo,sac] [--seeds 1,5]
[--ppo-updates 6] [--sac-steps 4000] [--out FILE.json]``.

Each measurement trains the ``paper`` preset (the paper's network sizes, batch sizes and update
schedule) on a shortened budget through `run_training`, which times the iterations after the
first (compiling) call. SAC's budget starts past its random steps (``learning_starts`` small),
so every timed step carries its updates, as in the 745k update steps of a full run. The table
gives the aggregate rate (all seeds) and the projected wall time of the full 750k-step preset.
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp

from benchmarks.env_throughput import machine
from x8jax import make_params
from x8jax.agents import registry
from x8jax.agents.host_loop import run_training

FULL_STEPS = 750_000


def ppo_config(updates: int):
    """The paper's PPO with ``updates`` iterations (6 envs x 2048 steps each)."""
    ppo = registry.get("ppo")
    return ppo.config("paper", total_timesteps=updates * ppo.config("paper").batch_size,
                      eval_every=updates)


def sac_config(steps: int):
    """The paper's SAC with a short budget whose timed blocks all include updates."""
    block = max(steps // 8, 1)
    return registry.get("sac").config("paper", total_timesteps=steps, learning_starts=block,
                                      buffer_size=steps, steps_per_iteration=block,
                                      eval_every=steps)


def measure(algo: str, seeds: int, args) -> dict:
    config = {"ppo": ppo_config, "sac": sac_config}[algo](
        args.ppo_updates if algo == "ppo" else args.sac_steps)
    trainer = registry.get(algo).make_trainer(config, make_params("nominal"))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in range(seeds)])
    _, timing = run_training(trainer, keys, progress=None, chunk=1)
    rate = timing["env_steps_per_s"]
    return {"algo": algo, "seeds": seeds, "env_steps_per_s": rate,
            "env_steps_per_s_per_seed": rate / seeds,
            "projected_full_run_s": FULL_STEPS * seeds / rate,
            "compile_and_first_iteration_s": timing["init_seconds"]
            + timing["first_call_seconds"]}


def main(argv=None) -> list:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--algos", default="ppo,sac")
    parser.add_argument("--seeds", default="1,5", help="comma-separated seed counts")
    parser.add_argument("--ppo-updates", type=int, default=6)
    parser.add_argument("--sac-steps", type=int, default=4000)
    parser.add_argument("--out", default=None, help="also write the rows as JSON here")
    args = parser.parse_args(argv)
    algos = args.algos.split(",")
    unknown = sorted(set(algos) - {"ppo", "sac"})
    if unknown:
        raise SystemExit(f"unknown algorithm(s) {unknown}; choose from ['ppo', 'sac']")
    seed_counts = [int(s) for s in args.seeds.split(",")]
    if min(seed_counts) < 1 or args.ppo_updates < 2 or args.sac_steps < 16:
        raise SystemExit("seeds must be >= 1, --ppo-updates >= 2, --sac-steps >= 16")
    print(f"machine: {machine()}")
    rows = []
    print(f"{'algo':5} {'seeds':>5} {'env-steps/s':>12} {'per seed':>10} "
          f"{'750k x seeds (s)':>17} {'compile (s)':>12}", flush=True)
    for algo in algos:
        for seeds in seed_counts:
            row = measure(algo, seeds, args)
            rows.append(row)
            print(f"{algo:5} {seeds:5d} {row['env_steps_per_s']:12,.0f} "
                  f"{row['env_steps_per_s_per_seed']:10,.0f} {row['projected_full_run_s']:17,.0f} "
                  f"{row['compile_and_first_iteration_s']:12.1f}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"machine": machine(), "rows": rows}, f, indent=1)
    return rows


if __name__ == "__main__":
    main()
