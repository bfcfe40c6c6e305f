"""Train TD-MPC2 seeds vmapped (`host_loop.run_training`), time it, and fly the planner.

``python -m benchmarks.tdmpc2_train [--preset small] [--variant base] [--seeds 2] [--steps N]
[--seed-steps N] [--steps-per-iteration N] [--chunk ITERATIONS] [--print-every SECONDS]
[--refs easy,medium,hard] [--targets N] [--eval-key N] [--untrained] [--set KEY=VALUE ...]
[--prior] [--checkpoint FILE.npz] [--policy DIR] [--out FILE.json]``. Prints the host loop's progress
(each line with the rate since the previous one: env-steps/s, or iterations/s in the burst),
then the no-wind avg RMSE of each reference set per seed and the nominal figure (mean of easy
and medium), with the time each part took, the machine and its load average; ``--out`` writes
the same as JSON, with the progress lines and the per-iteration metrics of every seed.
``--targets N`` flies only the first N of each set's 25 targets (a cheaper, noisier figure for
comparing settings side by side, as in an ablation; not the protocol's). ``--eval-key`` seeds
the evaluation's key (0 by default, as in the sweeps' no-wind evaluation): without wind it
only changes the planner's samples, so a few keys give the planner's spread.
``--untrained`` also flies the planner with the initial weights, the baseline a short budget has
to beat; ``--prior`` the trained policy prior alone. ``--set`` overrides any config field
(``--set eval_action=mean``). ``--checkpoint`` saves the training state after every chunk and
resumes from it: a finished run's checkpoint flies again without training (for example with
another evaluation planner). ``--policy DIR`` flies a policy a sweep saved (``runs/*/policy``)
instead of training, with ``--set`` applied to its config: the same models under another
evaluation setting (``--set eval_action=mean``).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import numpy as np

from benchmarks.tdmpc2_latency import machine
from experiments.cli_args import config_fields, typed_value
from x8jax import evaluate_policy, make_params
from x8jax.agents import checkpoint, registry, tdmpc2
from x8jax.agents.host_loop import run_training
from x8jax.task.targets import REFERENCE_SETS, targets_rad

ALGORITHM = registry.get("tdmpc2")


def fly(policy, params, refs, label: str, key, num_targets: int | None = None) -> dict:
    """``policy`` (the planner in evaluation mode, or the prior) on each no-wind reference set,
    or on its first ``num_targets`` targets: metrics and seconds."""
    results = {}
    for name in refs:
        start = time.time()
        metrics = evaluate_policy(policy, params, make_params("nominal"), name, key,
                                  num_targets=num_targets)
        metrics["seconds"] = time.time() - start
        results[name] = metrics
        per_seed = " / ".join(f"{v:.4f}" for v in metrics["rmse_per_seed"])
        print(f"{label} {name}: avg RMSE {metrics['rmse']:.4f} (per seed {per_seed}), fluct "
              f"{metrics['fluct']:.4f}, out of bounds {metrics['n_out_of_bounds']}, "
              f"{metrics['seconds']:.0f} s", flush=True)
    if {"easy", "medium"} <= set(results):
        nominal = [(a + b) / 2 for a, b in zip(results["easy"]["rmse_per_seed"],
                                               results["medium"]["rmse_per_seed"])]
        results["nominal"] = {"rmse": float(np.mean(nominal)), "rmse_per_seed": nominal}
        print(f"{label} nominal (easy + medium) / 2: {np.mean(nominal):.4f} (per seed "
              f"{' / '.join(f'{v:.4f}' for v in nominal)})", flush=True)
    return results


def set_overrides(parser: argparse.ArgumentParser, config, items) -> dict:
    """``--set KEY=VALUE`` items as config overrides typed like ``config``'s fields; an
    unknown key is a parser error listing the fields."""
    fields, overrides = config_fields(config), {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            parser.error(f"--set {item!r}: expected KEY=VALUE with KEY one of "
                         f"{', '.join(sorted(fields))}")
        overrides[key] = typed_value(item, fields[key], text)
    return overrides


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="small", choices=sorted(tdmpc2.TDMPC2Config.PRESETS))
    parser.add_argument("--variant", default="base", choices=sorted(ALGORITHM.variants))
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, help="total env steps per seed (default: preset)")
    parser.add_argument("--seed-steps", type=int, help="random steps and burst (default: preset)")
    parser.add_argument("--steps-per-iteration", type=int,
                        help="steps (or burst updates) per iteration; divides both budgets")
    parser.add_argument("--chunk", type=int,
                        help="iterations per host call (default: about 20 calls in all)")
    parser.add_argument("--print-every", type=float, default=15.0,
                        help="seconds between progress lines (0: after every call)")
    flight = parser.add_argument_group("the evaluation after training")
    flight.add_argument("--refs", default=",".join(REFERENCE_SETS),
                        help="no-wind reference sets to fly after training ('' for none)")
    flight.add_argument("--targets", type=int,
                        help="fly only the first N targets of each set (default: all 25)")
    flight.add_argument("--eval-key", type=int, default=0,
                        help="seed of the evaluation's key (the planner's samples)")
    flight.add_argument("--untrained", action="store_true",
                        help="also fly the planner with the untrained weights")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        dest="settings", help="override a config field (repeatable), e.g. "
                        "--set batch_size=64; read as the field's type")
    parser.add_argument("--prior", action="store_true",
                        help="also fly the trained policy prior alone, tanh(mean)")
    parser.add_argument("--checkpoint", help="save the training state here (.npz) after every "
                        "chunk, and resume from it")
    parser.add_argument("--policy", help="fly this saved TD-MPC2 policy (a sweep's "
                        "runs/.../policy) instead of training; --set changes its config")
    parser.add_argument("--out", help="write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.policy:
        return fly_saved(parser, args)
    overrides = {k: v for k, v in (("total_steps", args.steps), ("seed_steps", args.seed_steps),
                                   ("steps_per_iteration", args.steps_per_iteration))
                 if v is not None}
    overrides.update(set_overrides(parser, ALGORITHM.config(args.preset, args.variant),
                                   args.settings))
    try:
        config = ALGORITHM.config(args.preset, args.variant, **overrides)
    except ValueError as error:
        parser.error(str(error))
    refs = [r for r in args.refs.split(",") if r]
    if args.targets is not None and not 1 <= args.targets <= len(targets_rad("easy")):
        parser.error(f"--targets {args.targets}: expected 1 to {len(targets_rad('easy'))}")
    record = {"preset": args.preset, "variant": args.variant, "seeds": args.seeds,
              "config": config.to_dict(), "eval_key": args.eval_key, "targets": args.targets,
              "machine": machine(), "cpu_count": os.cpu_count(), "jax": jax.__version__,
              "load_average_start": os.getloadavg()}
    print(f"TD-MPC2 {args.preset}/{args.variant}: {config.total_steps:,} steps x {args.seeds} "
          f"seeds vmapped; machine: {record['machine']}; load average "
          f"{record['load_average_start'][0]:.1f}", flush=True)
    keys = jax.random.split(jax.random.PRNGKey(0), args.seeds)
    eval_key = jax.random.PRNGKey(args.eval_key)
    trainer = ALGORITHM.make_trainer(config, ALGORITHM.train_params(args.variant,
                                                                    make_params("nominal")))
    if args.untrained:
        untrained = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(
            keys, trainer.default_hyper)[0].params
        record["untrained"] = fly(tdmpc2.evaluation_policy(config), untrained, refs, "untrained",
                                  eval_key, args.targets)

    record["progress"] = []

    def progress(line):
        print(line, flush=True)
        record["progress"].append(line)

    result, timing = run_training(trainer, keys, progress=progress, label="tdmpc2",
                                  print_every_s=args.print_every, chunk=args.chunk,
                                  checkpoint=args.checkpoint)
    record["timing"] = timing
    record["train_seconds"] = timing["train_seconds"]
    record["metrics"] = {name: np.asarray(values).tolist()  # (seeds, iterations)
                         for name, values in jax.device_get(result["metrics"]).items()}
    steps = args.seeds * config.total_steps
    print(f"trained {config.total_steps:,} steps x {args.seeds} seeds in "
          f"{record['train_seconds']:.0f} s ({steps / record['train_seconds']:.1f} env-steps/s "
          f"aggregate, compile included)", flush=True)
    start = time.time()
    record["trained"] = fly(tdmpc2.evaluation_policy(config), result["policy_params"], refs,
                            "trained", eval_key, args.targets)
    if args.prior:
        record["prior"] = fly(tdmpc2.prior_policy(config), result["policy_params"], refs,
                              "prior alone", eval_key, args.targets)
    record["eval_seconds"] = time.time() - start
    record["load_average_end"] = os.getloadavg()
    print(f"evaluation {record['eval_seconds']:.0f} s; load average at the end "
          f"{record['load_average_end'][0]:.1f}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(record, f, indent=1, default=float)
        print(f"wrote {args.out}")


def fly_saved(parser: argparse.ArgumentParser, args) -> None:
    """``--policy``: the saved models flown on ``--refs`` with ``--set`` applied to their
    config (the planner's evaluation settings, say); prints, and writes ``--out``."""
    saved = checkpoint.load_policy(args.policy)
    if not isinstance(saved.config, tdmpc2.TDMPC2Config):
        parser.error(f"--policy {args.policy}: a {type(saved.config).__name__} policy, not a "
                     "TD-MPC2 one")
    try:
        config = saved.config.replace(**set_overrides(parser, saved.config, args.settings))
    except ValueError as error:
        parser.error(str(error))
    refs = [r for r in args.refs.split(",") if r]
    eval_key = jax.random.PRNGKey(args.eval_key)
    record = {"policy": args.policy, "config": config.to_dict(), "eval_key": args.eval_key,
              "machine": machine(), "jax": jax.__version__,
              "load_average_start": os.getloadavg(),
              "trained": fly(tdmpc2.evaluation_policy(config), saved.params, refs, "saved",
                             eval_key, args.targets)}
    if args.prior:
        record["prior"] = fly(tdmpc2.prior_policy(config), saved.params, refs, "prior alone",
                              eval_key, args.targets)
    record["load_average_end"] = os.getloadavg()
    if args.out:
        with open(args.out, "w") as f:
            json.dump(record, f, indent=1, default=float)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
