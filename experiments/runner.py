"""Runs a sweep: build (or train) each controller, evaluate it, write records as they finish.

Each run has a directory ``DIR/runs/<controller>-<variant>-<train scenario>-<preset>-<n>seeds-
<fingerprint>`` (the fingerprint hashes the full config, seeds and training EnvParams) holding
its setup, training progress (saved after every chunk), the trained policy and learning curves.
Records go to ``DIR/summary.json`` (a list) after every evaluation, keyed by the run's
fingerprint and the evaluation setting; ``summary.md``, ``summary.csv``, the figures and
``report.md`` are rewritten from them. A rerun skips every finished record, loads a trained
policy instead of retraining it and resumes an interrupted training from its last chunk.
"""

from __future__ import annotations

import json
import os
import shutil
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.controllers import obtain, run_setup
from experiments.paper_values import paper_trained_on, paper_value
from experiments.sweeps import expand
from experiments import figures
from experiments.reports import CSV_KEYS, PRESET_LABELS, write_csv, write_markdown, write_report
from experiments.tables import set_text
from x8jax import evaluate_policy, make_params, targets_rad
from x8jax.agents import sharding
from x8jax.agents.interrupt import Interrupted, check_stop
from x8jax.agents.presets import key_sets_for
from x8jax.task.evaluate import make_first_seed_rollout, seed_statistics

RECORD_KEY = ("controller", "variant", "train_scenario", "preset", "config_id", "scenario",
              "level", "refs", "n_seeds_requested", "n_key_sets")


def record_key(record: dict) -> tuple:
    return tuple(record.get(k) for k in RECORD_KEY)


# What one run's records share but its config id: a run whose preset, variant settings or code
# changed keeps this key and gets another config id.
RUN_KEY = ("controller", "variant", "train_scenario", "preset", "n_seeds_requested", "overrides")


def run_fields(run, preset: str, n_seeds: int, config_id: str, changes: dict) -> dict:
    """What every record of a run carries about the run (its `RUN_KEY` and config id)."""
    return {"controller": run.controller, "variant": run.variant,
            "train_scenario": run.train_scenario, "preset": preset, "config_id": config_id,
            "n_seeds_requested": n_seeds, **({"overrides": changes} if changes else {})}


def stale_records(records: list, base: dict) -> list:
    """The records of ``base``'s run (the same `RUN_KEY`) made under another config id: what a
    change of its preset or code left in the folder."""
    return [r for r in records if all(r.get(k) == base.get(k) for k in RUN_KEY)
            and r.get("config_id") != base["config_id"]]


def stale_text(stale: list) -> str:
    ids = ", ".join(sorted({str(r.get("config_id")) for r in stale}))
    return f"{len(stale)} stale record(s) of config {ids}"


def drop_stale(out_dir: str, records: list, run, base: dict) -> list:
    """``records`` without ``base``'s run's stale ones, written at once (a later merge with the
    file would bring them back otherwise), with their run directories removed, so that the run
    trains again (its trajectories name their config id, and are flown again anyway)."""
    stale = stale_records(records, base)
    if not stale:
        return records
    for config_id in {r["config_id"] for r in stale}:
        shutil.rmtree(run_directory(out_dir, run, base["preset"], base["n_seeds_requested"],
                                    config_id), ignore_errors=True)
    gone = {record_key(r) for r in stale}
    kept = [r for r in records if record_key(r) not in gone]
    save_records(out_dir, kept)
    log(f"  {run.controller}/{run.variant}: removed {stale_text(stale)} (--replace-stale)")
    return kept


def ensure_writable(out_dir: str) -> None:
    """Create ``out_dir`` and check a file can be written there, before any work starts."""
    probe = os.path.join(out_dir, ".write-test")
    try:
        os.makedirs(out_dir, exist_ok=True)
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as error:
        raise ValueError(f"--out {out_dir}: cannot write there ({error.strerror})") from None


def combine_key_sets(metrics: list) -> dict:
    """One setting's metrics from its key sets' `evaluate_policy` results: per seed the mean
    over key sets, then mean and SEM over seeds; the RMSE's spread over key sets (standard
    deviation, None for one key set) and its value per key set."""
    per_key = [m["rmse"] for m in metrics]
    out = seed_statistics({name: np.mean([m[f"{name}_per_seed"] for m in metrics], axis=0)
                           for name in ("rmse", "fluct")})
    out.update(roll_rmse=float(np.mean([m["roll_rmse"] for m in metrics])),
               pitch_rmse=float(np.mean([m["pitch_rmse"] for m in metrics])),
               n_out_of_bounds=int(sum(m["n_out_of_bounds"] for m in metrics)),
               n_key_sets=len(metrics), rmse_per_key=per_key,
               rmse_spread=float(np.std(per_key, ddof=1)) if len(per_key) > 1 else None)
    return out


def evaluate_key_sets(policy, params_batch, scenario: str, level: str, refs: str,
                      key_sets: int, eval_key: int = 0, **protocol) -> dict:
    """`combine_key_sets` of the setting flown with keys ``eval_key``, ``eval_key + 1``, ...
    (``protocol``: `evaluate_policy`'s ``num_steps`` and ``num_targets``)."""
    env_params = make_params(scenario, level)
    return combine_key_sets([evaluate_policy(policy, params_batch, env_params, refs,
                                             key=jax.random.PRNGKey(eval_key + k), **protocol)
                             for k in range(key_sets)])


def load_records(path: str) -> list:
    """The records (a JSON list) at ``path``, [] if there is no file; a corrupt or truncated
    file is a ValueError that names it and the way out."""
    if not os.path.exists(path):
        return []
    try:
        with open(path) as f:
            records = json.load(f)
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        records = error
    if not isinstance(records, list):
        problem = (f"not valid JSON ({records})" if isinstance(records, Exception)
                   else f"a JSON {type(records).__name__}, not a list of records")
        raise ValueError(f"{path} is {problem}: delete it (or move it aside) and rerun the "
                         f"same command; the records it held are evaluated again, trained "
                         f"policies are loaded from their run directories, not retrained")
    return records


def write_json_atomic(path: str, data) -> None:
    """``data`` as JSON at ``path``, via a temporary file fsynced before the rename: a kill or
    a power cut never leaves half a file."""
    tmp = f"{path}.{os.getpid()}.tmp"  # one per writer: two never share a temporary file
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def merge_records(on_disk: list, ours: list) -> list:
    """``ours`` after every record of ``on_disk`` whose `record_key` none of ours has: what
    another writer added since we read the file survives our write."""
    keys = {record_key(r) for r in ours}
    return [r for r in on_disk if record_key(r) not in keys] + ours


def save_sweep_records(out_dir: str, records: list) -> list:
    """`save_records` of ``records`` merged (`merge_records`) into the summary.json on disk,
    re-read just before the write; returns the merged list."""
    merged = merge_records(load_records(os.path.join(out_dir, "summary.json")), records)
    save_records(out_dir, merged)
    return merged


def save_records(out_dir: str, records: list, csv_keys=CSV_KEYS) -> None:
    """summary.json (atomically), summary.md and summary.csv (columns ``csv_keys``)."""
    os.makedirs(out_dir, exist_ok=True)
    write_json_atomic(os.path.join(out_dir, "summary.json"), records)
    write_markdown(records, os.path.join(out_dir, "summary.md"))
    write_csv(records, os.path.join(out_dir, "summary.csv"), csv_keys)


def trajectory_settings(run) -> list:
    """One trajectory per scenario of a run: the hardest level and reference set it flies."""
    chosen = {}
    for e in run.evaluations:
        chosen[e.scenario] = e  # evaluations are listed from easy/off to hard/severe
    return list(chosen.values())


def trajectory_name(run, evaluation) -> str:
    """One file name per run and setting (two runs of a controller and variant trained on
    different scenarios fly the same settings)."""
    return (f"{run.controller}_{run.variant}_{run.train_scenario}-trained_{evaluation.scenario}_"
            f"{evaluation.level}_{evaluation.refs}_0")


def trajectories_to_fly(out_dir: str, run, config_id: str) -> list:
    """The run's trajectory settings whose file is missing or was flown by another config."""
    todo = []
    for e in trajectory_settings(run):
        path = os.path.join(out_dir, "trajectories", trajectory_name(run, e) + ".npz")
        if not os.path.exists(path):
            todo.append(e)
            continue
        with np.load(path) as data:
            if "config_id" not in data or str(data["config_id"]) != config_id:
                todo.append(e)
    return todo


def save_trajectories(out_dir, run, config_id, policy, params_batch, eval_key) -> None:
    """Seed 0 flying the first target of each setting `trajectories_to_fly` names, as .npz
    with the config id that flew it."""
    folder = os.path.join(out_dir, "trajectories")
    os.makedirs(folder, exist_ok=True)
    fly = make_first_seed_rollout(policy)
    for e in trajectories_to_fly(out_dir, run, config_id):
        traj = fly(params_batch, make_params(e.scenario, e.level),
                   jnp.asarray(targets_rad(e.refs)[:1]), jax.random.PRNGKey(eval_key))
        data = {k: np.asarray(getattr(traj, k)[0]) for k in ("attitude", "target", "surfaces")}
        data["time_s"] = 0.01 * np.arange(1, data["attitude"].shape[0] + 1)
        np.savez(os.path.join(folder, trajectory_name(run, e) + ".npz"), config_id=config_id,
                 **data)


# Appended to figure titles, so a figure seen on its own says how far to trust it.
FIGURE_LABELS = {p: f" [{p} preset: {label}]" for p, label in PRESET_LABELS.items()}


def figure_label(preset: str, records: list) -> str:
    """What figure titles end with: the preset's note, and the ``--set`` overrides of any run
    in ``records`` (settings of ours, not the paper's)."""
    overridden = sorted({f"{r['controller']}/{r['variant']} {set_text(r)}" for r in records
                         if r.get("overrides")})
    return FIGURE_LABELS.get(preset, "") + (
        f" [ours, --set: {'; '.join(overridden)}]" if overridden else "")


def write_figures(out_dir: str, records: list, preset: str = "paper",
                  error_key: str = "rmse_sem", error_label: str = "SEM") -> list:
    """Every figure the saved results allow; returns the paths written. The wind bars' error
    bars are each record's ``error_key`` (``error_label`` in the title)."""
    folder = os.path.join(out_dir, "figures")
    os.makedirs(folder, exist_ok=True)
    label = figure_label(preset, records)
    written = []
    for scenario in ("turbulence", "gusts"):
        path = os.path.join(folder, f"{scenario}_bars.png")
        if figures.wind_bars(records, scenario, path, label, error_key, error_label):
            written.append(path)
    path = os.path.join(folder, "robustness_bars.png")
    if figures.robustness_bars(records, path, label):
        written.append(path)
    traj_dir = os.path.join(out_dir, "trajectories")
    for name in sorted(os.listdir(traj_dir)) if os.path.isdir(traj_dir) else []:
        source = os.path.join(traj_dir, name)
        path = os.path.join(folder, name.replace(".npz", ".png"))
        if not (os.path.exists(path) and os.path.getmtime(path) >= os.path.getmtime(source)):
            data = np.load(source)
            figures.trajectory(data["time_s"], data["attitude"], data["target"],
                               data["surfaces"], path,
                               title=name.replace(".npz", "").replace("_", " ") + label)
        written.append(path)
    return written + write_learning_curves(records, folder, label)


def write_learning_curves(records: list, folder: str, label: str = "") -> list:
    """Per training scenario and metric, every trained run's curve (mean over seeds, min-max
    band) from its ``curves.npz``."""
    runs = {}
    for r in records:
        path = os.path.join(os.path.dirname(r.get("policy_path") or ""), "curves.npz")
        if r.get("policy_path") and os.path.exists(path):
            runs[(r["train_scenario"], f"{r['controller']}/{r['variant']}")] = path
    written = []
    for metric, ylabel in (("episode_return", "training episode return (raw reward)"),
                           ("eval_rmse", "periodic evaluation avg RMSE [rad]")):
        for scenario in sorted({s for s, _ in runs}):
            curves = {}
            for (s, name), path in sorted(runs.items()):
                data = np.load(path)
                if s != scenario or metric not in data:
                    continue
                values = np.atleast_2d(data[metric])
                keep = np.isfinite(values).all(axis=0)
                if keep.any():
                    curves[name] = (data["steps"][keep], values[:, keep])
            path = os.path.join(folder, f"learning_{metric}_{scenario}.png")
            if figures.learning_curves(curves, path, ylabel=ylabel,
                                       title=f"trained on {scenario}{label}"):
                written.append(path)
    return written


def log(message: str) -> None:
    print(message, flush=True)


def run_directory(out_dir: str, run, preset: str, n_seeds: int, config_id: str) -> str:
    return os.path.join(out_dir, "runs", f"{run.controller}-{run.variant}-{run.train_scenario}-"
                        f"{preset}-{n_seeds}seeds-{config_id}")


def check_counts(seeds: int | None, key_sets: int | None) -> None:
    """Refuse a seed or key-set count below 1 (None: the preset's)."""
    if seeds is not None and seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    if key_sets is not None and key_sets < 1:
        raise ValueError(f"--key-sets must be at least 1, got {key_sets}")


def run_sweep(sweep: str, out_dir: str, preset: str = "quick", seeds: int | None = None,
              algos=None, variants=None, eval_key: int = 0, key_sets: int | None = None,
              overrides: dict | None = None, metric_log=None,
              replace_stale: bool = False) -> list:
    """Run (or resume) ``sweep``; ``seeds`` None trains each controller on its preset count,
    ``key_sets`` None flies each wind setting with the preset's number of evaluation key sets;
    ``overrides`` maps a controller to config fields set over its preset (``--set``), recorded
    with its runs (and in their fingerprints, through the config); ``metric_log`` (an
    `experiments.metric_logs.MetricLog`, ``--log``) gets every training's progress metrics.
    A run's records of an older config id (`stale_records`) are kept and named in the log,
    or with ``replace_stale`` removed with their run directory before the run trains again."""
    check_counts(seeds, key_sets)
    runs = expand(sweep, algos, variants)
    writer = sharding.is_writer()  # in a jax.distributed group, process 0 writes the records
    summary = os.path.join(out_dir, "summary.json")
    records = load_records(summary)
    done = {record_key(r) for r in records}
    n_evals = sum(len(r.evaluations) for r in runs)
    log(f"sweep {sweep}: {len(runs)} run(s), {n_evals} evaluation(s), preset {preset}, "
        f"{'preset' if seeds is None else seeds} seed(s) -> {out_dir}  "
        f"[{jax.devices()[0].platform}]")
    start, finished = time.time(), 0
    for run in runs:
        controller, n_seeds, setup = run_setup(run, preset, seeds, overrides)
        changes = (overrides or {}).get(run.controller, {})
        config_id = setup.fingerprint()
        base = run_fields(run, preset, n_seeds, config_id, changes)
        stale = stale_records(records, base)
        if stale and replace_stale and writer:
            records = drop_stale(out_dir, records, run, base)
            done = {record_key(r) for r in records}
        elif stale:
            log(f"  {run.controller}/{run.variant}: {stale_text(stale)} kept beside today's "
                f"config {config_id} (--replace-stale removes them)")
        n_keys = {e: key_sets_for(preset, controller, e.scenario, key_sets)
                  for e in run.evaluations}
        todo = [e for e in run.evaluations
                if record_key({**base, **vars(e), "n_key_sets": n_keys[e]}) not in done]
        if not todo:
            finished += len(run.evaluations)
            log(f"  {run.controller}/{run.variant}: all {len(run.evaluations)} done, skipped")
            run_dir = run_directory(out_dir, run, preset, n_seeds, config_id)
            saved = not controller.trained or os.path.exists(
                os.path.join(run_dir, "policy", "policy.json"))  # never train for a figure
            if (writer and saved and jax.process_count() == 1
                    and trajectories_to_fly(out_dir, run, config_id)):
                policy, params_batch, _ = obtain(controller, setup, run.variant, run_dir, log)
                save_trajectories(out_dir, run, config_id, policy, params_batch, eval_key)
                log(f"  {run.controller}/{run.variant}: its trajectories flown again")
            continue
        finished += len(run.evaluations) - len(todo)
        try:
            run_log = None if metric_log is None or not controller.trained else (
                metric_log.for_run(f"{run.controller}-{run.variant}-{run.train_scenario}",
                                   setup.seeds))
            policy, params_batch, extras = obtain(
                controller, setup, run.variant, run_directory(out_dir, run, preset, n_seeds,
                                                              config_id), log, run_log)
        except Interrupted as stop:  # stopped in its training: what the sweep kept, too
            stop.kept.append(f"{len(records)} record(s) in {summary}")
            raise
        for e in todo:
            t0 = time.time()
            metrics = evaluate_key_sets(policy, params_batch, e.scenario, e.level, e.refs,
                                        n_keys[e], eval_key)
            record = {**base, **vars(e), **metrics, **extras}
            if paper_trained_on(record):  # the paper's numbers only beside its own protocol
                record.update(paper_value(run.controller, run.variant, e.scenario, e.level,
                                          e.refs))
            records.append(record)
            if writer:
                records = save_sweep_records(out_dir, records)
            finished += 1
            elapsed = time.time() - t0
            steps = metrics["n_seeds"] * n_keys[e] * 25 * 2000
            spread = ("" if metrics["rmse_spread"] is None else
                      f" (± {metrics['rmse_spread']:.4f} over {n_keys[e]} key sets)")
            log(f"  [{finished}/{n_evals}] {run.controller}/{run.variant} {e.scenario} {e.level} "
                f"{e.refs}: rmse {metrics['rmse']:.4f}{spread} fluct {metrics['fluct']:.5f} "
                f"oob {metrics['n_out_of_bounds']}  ({elapsed:.1f} s, {steps / elapsed:,.0f} "
                f"steps/s, {time.time() - start:.0f} s elapsed)")
            check_stop(f"{len(records)} record(s) in {summary}")
        if writer:
            save_trajectories(out_dir, run, config_id, policy, params_batch, eval_key)
            write_outputs(out_dir, records, sweep, preset)
    if writer:
        records = save_sweep_records(out_dir, records)
        written = write_outputs(out_dir, records, sweep, preset)
        log(f"wrote {out_dir}/summary.json, summary.csv, summary.md, report.md and "
            f"{len(written)} figure(s) ({time.time() - start:.0f} s)")
    return records


def write_outputs(out_dir: str, records: list, sweep: str, preset: str) -> list:
    """Figures, then report.md that shows them beside the tables."""
    written = write_figures(out_dir, records, preset)
    write_report(records, os.path.join(out_dir, "report.md"), sweep, preset,
                 [os.path.relpath(p, out_dir) for p in written])
    return written
