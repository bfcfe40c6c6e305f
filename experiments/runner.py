"""Runs a sweep: build (or train) each controller, evaluate it, write records as they finish.

Records go to ``DIR/summary.json`` (a list) after every evaluation, and ``DIR/summary.md`` is
rewritten from them; a rerun skips every record already there, so an interrupted sweep loses at
most the evaluation in flight.
"""

from __future__ import annotations

import json
import os
import time

import jax
import jax.numpy as jnp

from experiments.controllers import get_controller
from experiments.paper_values import paper_value
from experiments.sweeps import expand
from experiments.tables import write_markdown
from x8jax import evaluate_policy, make_params

RECORD_KEY = ("controller", "variant", "train_scenario", "preset", "scenario", "level", "refs",
              "n_seeds_requested")


def record_key(record: dict) -> tuple:
    return tuple(record.get(k) for k in RECORD_KEY)


def load_records(path: str) -> list:
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return json.load(f)


def save_records(out_dir: str, records: list) -> None:
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, "summary.json")
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(records, f, indent=1)
    os.replace(tmp, path)  # atomic: a kill never leaves a half-written summary
    write_markdown(records, os.path.join(out_dir, "summary.md"))


def log(message: str) -> None:
    print(message, flush=True)


def run_sweep(sweep: str, out_dir: str, preset: str = "quick", seeds: int = 5, algos=None,
              variants=None, eval_key: int = 0) -> list:
    if seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    runs = expand(sweep, algos, variants)
    records = load_records(os.path.join(out_dir, "summary.json"))
    done = {record_key(r) for r in records}
    n_evals = sum(len(r.evaluations) for r in runs)
    log(f"sweep {sweep}: {len(runs)} run(s), {n_evals} evaluation(s), preset {preset}, "
        f"{seeds} seed(s) -> {out_dir}  [{jax.devices()[0].platform}]")
    start, finished = time.time(), 0
    for run in runs:
        controller = get_controller(run.controller)
        n_seeds = seeds if controller.trained else 1
        base = {"controller": run.controller, "variant": run.variant,
                "train_scenario": run.train_scenario, "preset": preset,
                "n_seeds_requested": n_seeds}
        todo = [e for e in run.evaluations
                if record_key({**base, **vars(e)}) not in done]
        if not todo:
            finished += len(run.evaluations)
            log(f"  {run.controller}/{run.variant}: all {len(run.evaluations)} done, skipped")
            continue
        finished += len(run.evaluations) - len(todo)
        policy, params_batch, extras = controller.build(
            run.variant, preset, make_params(run.train_scenario), n_seeds, log)
        for e in todo:
            t0 = time.time()
            metrics = evaluate_policy(policy, params_batch, make_params(e.scenario, e.level),
                                      e.refs, key=jax.random.PRNGKey(eval_key))
            record = {**base, **vars(e), **metrics,
                      **paper_value(run.controller, run.variant, e.scenario, e.level, e.refs),
                      **extras}
            records.append(record)
            save_records(out_dir, records)
            finished += 1
            elapsed = time.time() - t0
            steps = metrics["n_seeds"] * 25 * 2000
            log(f"  [{finished}/{n_evals}] {run.controller}/{run.variant} {e.scenario} {e.level} "
                f"{e.refs}: rmse {metrics['rmse']:.4f} fluct {metrics['fluct']:.5f} "
                f"oob {metrics['n_out_of_bounds']}  ({elapsed:.1f} s, {steps / elapsed:,.0f} "
                f"steps/s, {time.time() - start:.0f} s elapsed)")
    save_records(out_dir, records)
    return records
