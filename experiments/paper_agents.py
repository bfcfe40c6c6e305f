"""The paper's own trained agents flown in x8jax: ``python -m experiments paper-agents``.

Every checkpoint folder found under the models directory (``ALGO/VARIANT/seed_N.pt``, read by
`x8jax.interop.paper_checkpoints`) flies the paper's protocol for its variant (`PROTOCOL`): no
wind on easy, medium and hard targets for base, CAPS and AVP; the turbulence (Figure 4) or gusts
(Figure 5) scenario at every level on easy and medium for the wind-trained ``turbulence`` and
``gusts`` models, compared with the paper's wind rows (the paper's PPO and SAC wind agents are
its CAPS variant). The PID flies beside them on the same settings.

A wind setting is flown once per evaluation key set (key set i is ``jax.random.PRNGKey(i)``, so
key set 0 is the sweeps' key) and summarised by the mean, the spread (standard deviation over key
sets) and the per-key values; no-wind settings draw nothing random and fly key set 0 only. Each
wind setting is also flown with the paper's own evaluation randomness (`REPLAY`: its seeds,
directions and JSBSim turbulence stream, the filter state carried across episodes and levels,
`validation.paper_replay`), recorded as ``replay_rmse`` beside the key sets' mean. Each
evaluation is a record of ``DIR/evaluations.json``, keyed by `EVALUATION_KEY` and written
atomically as soon as it is flown, so a killed run loses nothing and a rerun skips what is
done; ``summary.json``/``.csv``/``.md``, ``report.md`` and the figures are rebuilt from them.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import jax

from experiments.controllers import make_setup, obtain
from experiments.paper_values import WIND_VARIANT, paper_value
from experiments.runner import (combine_key_sets, load_records, log, save_records,
                                save_trajectories, write_figures, write_json_atomic)
from experiments.sweeps import NO_WIND_EVALS, WIND_EVALS, Run
from experiments.reports import CSV_KEYS, write_report
from experiments.tables import fmt, no_wind_tables, wind_table
from x8jax import LEVELS, REFERENCE_SETS, evaluate_policy, make_params
from x8jax.agents import registry
from x8jax.interop.paper_checkpoints import (ALGORITHMS, LAYOUT, SOURCE, available,
                                            load_paper_agents)
from validation.paper_errors import error_table, signed_percent
from validation.paper_replay import replay

DEFAULT_OUT = "results/paper-agents"
MODELS_SUBPATH = Path("shared") / "paper-models"
EVALUATIONS = "evaluations.json"
# checkpoint variant -> (what it was trained on, what it flies)
PROTOCOL = {**{variant: ("nominal", NO_WIND_EVALS) for variant in ("base", "caps", "avp")},
            "turbulence": ("turbulence_mix", WIND_EVALS["turbulence"]),
            "gusts": ("gusts_mix", WIND_EVALS["gusts"])}
EVALUATION_KEY = ("controller", "variant", "scenario", "level", "refs", "key_set")
REPLAY = "replay"  # the key_set of an evaluation flown with the paper's own randomness
SETTING_KEY = EVALUATION_KEY[:-1]
SUMMARY_CSV_KEYS = CSV_KEYS + ("source", "paper_variant", "n_key_sets", "rmse_spread",
                               "rmse_rel_error", "replay_rmse", "replay_rel_error")
SPREAD_LABEL = "std over key sets"


def default_models_dir() -> Path:
    """``../shared/paper-models`` beside the repository, or else beside the working directory."""
    candidates = [Path(__file__).resolve().parents[1].parent / MODELS_SUBPATH,
                  Path("..") / MODELS_SUBPATH]
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise ValueError(f"no --models given and no checkpoints at {' or '.join(map(str, candidates))}"
                     f": expected {LAYOUT}, from {SOURCE}")


def resolve_models_dir(models) -> Path:
    """The checkpoints' folder: ``models`` (--models) if given, else `default_models_dir`."""
    if models is None:
        return default_models_dir()
    if not Path(models).is_dir():
        raise ValueError(f"--models {models}: no such directory; expected {LAYOUT}, from "
                         f"{SOURCE}")
    return Path(models)


def check_choices(option: str, values, allowed) -> None:
    """Each of ``values`` (None: no choice made) must be one of ``allowed``."""
    for value in values or ():
        if value not in allowed:
            raise ValueError(f"unknown {option} {value!r}; choose from {', '.join(allowed)}")


def plan(found: dict, algos=None, variants=None, refs=None, levels=None) -> list:
    """The checkpoint runs (`Run`s of `PROTOCOL`) for the folders ``found`` ({algo: variants}),
    kept to the chosen algorithms, variants, reference sets and wind levels, then the PID's run
    over every setting they fly."""
    check_choices("algorithm", algos, sorted(ALGORITHMS))
    check_choices("variant", variants, list(PROTOCOL))
    check_choices("reference set", refs, list(REFERENCE_SETS))
    check_choices("wind level", levels, list(LEVELS))

    def keep(e) -> bool:  # --levels limits the wind levels; no-wind settings are level off
        return ((refs is None or e.refs in refs)
                and (levels is None or e.scenario == "nominal" or e.level in levels))

    runs = []
    for algo in sorted(found):
        for variant in [v for v in PROTOCOL if v in found[algo]]:
            train_scenario, evaluations = PROTOCOL[variant]
            chosen = tuple(filter(keep, evaluations))
            if ((algos is None or algo in algos) and (variants is None or variant in variants)
                    and chosen):
                runs.append(Run(algo, variant, train_scenario, chosen))
    if not runs:
        raise ValueError(f"no checkpoint to fly for algos={algos} variants={variants} refs={refs} "
                         f"levels={levels}; found {found or 'none'} (expected {LAYOUT})")
    flown = {e for r in runs for e in r.evaluations}
    every = NO_WIND_EVALS + WIND_EVALS["turbulence"] + WIND_EVALS["gusts"]
    return runs + [Run("pid", "base", "nominal", tuple(e for e in every if e in flown))]


def key_sets_for(scenario: str, key_sets: int) -> list:
    """Evaluation key sets of a scenario: one without wind (nothing random), else ``key_sets``
    and the replay of the paper's own randomness."""
    return [0] if scenario == "nominal" else list(range(key_sets)) + [REPLAY]


def evaluate(policy, params, e, key_set, replays: dict) -> dict:
    """Protocol metrics of setting ``e`` under ``key_set``: a random key, or the paper's
    replayed randomness (one replay flies every level of a scenario and reference set in the
    paper's order; ``replays`` keeps it for the other levels)."""
    if key_set != REPLAY:
        return evaluate_policy(policy, params, make_params(e.scenario, e.level), e.refs,
                               key=jax.random.PRNGKey(key_set))
    if (e.scenario, e.refs) not in replays:
        replays[(e.scenario, e.refs)] = replay(policy, params, e.scenario, e.refs,
                                               jax.random.PRNGKey(0))
    return {k: v for k, v in replays[(e.scenario, e.refs)][e.level].items() if k != "raw"}


def agents(run: Run, models_dir: Path) -> tuple:
    """``(policy, params batch, fields every record of the run carries)``."""
    if run.controller == "pid":
        pid = registry.get("pid")  # nothing trained, so no run directory
        policy, params, _ = obtain(pid, make_setup(pid, "base", None, make_params("nominal"), 1),
                                   "base", "", log)
        return policy, params, {"source": "x8jax", "paper_variant": "base"}
    policy, params, seeds = load_paper_agents(models_dir, run.controller, run.variant)
    wind_trained = run.train_scenario != "nominal"
    return policy, params, {
        "source": "paper-checkpoint", "seeds": seeds,
        "checkpoints": str(models_dir / run.controller / run.variant),
        "paper_variant": WIND_VARIANT[run.controller] if wind_trained else run.variant}


def setting_summary(evaluations: list) -> dict:
    """One setting's record from its key sets' evaluations (`combine_key_sets`) and its replay
    of the paper's randomness, with the paper's value and our signed errors against it."""
    replayed = [r for r in evaluations if r["key_set"] == REPLAY]
    evaluations = sorted((r for r in evaluations if r["key_set"] != REPLAY),
                         key=lambda r: r["key_set"])
    first = evaluations[0]
    record = {k: v for k, v in first.items() if k not in ("key_set", "metrics")}
    record.update(combine_key_sets([r["metrics"] for r in evaluations]),
                  key_sets=[r["key_set"] for r in evaluations],
                  replay_rmse=replayed[0]["metrics"]["rmse"] if replayed else None,
                  **paper_value(first["controller"], first["paper_variant"], first["scenario"],
                                first["level"], first["refs"]))
    paper = record.get("paper_rmse")
    relative = lambda value: None if paper is None or value is None else (value - paper) / paper
    record.update(rmse_rel_error=relative(record["rmse"]),
                  replay_rel_error=relative(record["replay_rmse"]))
    return record


def summarize(evaluations: list) -> list:
    """One record per setting (`SETTING_KEY`), in the order the settings were first flown."""
    groups = {}
    for r in evaluations:
        groups.setdefault(tuple(r[k] for k in SETTING_KEY), []).append(r)
    return [setting_summary(group) for group in groups.values()]


def comparison_table(records: list) -> str:
    """Every setting: ours (mean over key sets) ± spread and ± SEM, the paper's, signed error."""
    lines = ["### Ours beside the paper", "",
             "| controller | variant | source | scenario | level | refs | seeds | key sets | "
             f"avg RMSE | ± {SPREAD_LABEL} | ± SEM (seeds) | paper | signed error | replayed | "
             "signed error |", "|" + "---|" * 15]
    for r in records:
        lines.append(f"| {r['controller']} | {r['variant']} | {r['source']} | {r['scenario']} | "
                     f"{r['level']} | {r['refs']} | {r['n_seeds']} | {r['n_key_sets']} | "
                     f"{fmt(r['rmse'])} | {fmt(r['rmse_spread'])} | {fmt(r['rmse_sem'])} | "
                     f"{fmt(r.get('paper_rmse'))} | {signed_percent(r['rmse_rel_error'])} | "
                     f"{fmt(r.get('replay_rmse'))} | {signed_percent(r.get('replay_rel_error'))} |")
    return "\n".join(lines)


def error_summary(records: list) -> str:
    """`error_table` under its heading ("" if no record has a paper value)."""
    table = error_table(records)
    return f"### Signed error against the paper\n\n{table}" if table else ""


HEADING = ("Report: the paper's agents in x8jax\n\n"
           "The paper's own trained PPO and SAC agents (its published checkpoints, from "
           f"{SOURCE}) flown in x8jax on the paper's protocol, with x8jax's PID beside them. "
           "Wind settings are flown once per evaluation key set (key set i = PRNGKey(i)); ours "
           f"is their mean, ± {SPREAD_LABEL} their standard deviation, ± SEM the standard error "
           "over the trained seeds of the key-set mean. Replayed = flown with the paper's own "
           "evaluation randomness (its reset seeds, numpy wind and gust directions and JSBSim's "
           "turbulence stream, filters carried across episodes and levels; "
           "`validation/paper_replay.py`). The wind-trained checkpoints "
           "(variants turbulence, gusts) are compared with the paper's wind rows, which are "
           "its CAPS agents; signed error = (ours - paper) / paper.")


def write_outputs(out_dir: str, records: list) -> list:
    """Figures (wind bars with the key-set spread), then report.md with the tables."""
    written = write_figures(out_dir, records, error_key="rmse_spread", error_label=SPREAD_LABEL)
    sections = [error_summary(records), comparison_table(records), no_wind_tables(records),
                wind_table(records, "turbulence"), wind_table(records, "gusts")]
    write_report(records, os.path.join(out_dir, "report.md"), "paper-agents", "paper",
                 [os.path.relpath(p, out_dir) for p in written], heading=HEADING,
                 sections=[s for s in sections if s])
    return written


def run_paper_agents(models=None, out_dir: str = DEFAULT_OUT, key_sets: int = 4, algos=None,
                     variants=None, refs=None, levels=None) -> list:
    """Fly (or resume) every chosen checkpoint and the PID; returns the summary records."""
    if key_sets < 1:
        raise ValueError(f"--key-sets must be at least 1, got {key_sets}")
    models_dir = resolve_models_dir(models)
    found = available(models_dir)
    for algo, names in found.items():
        for name in names:
            if name not in PROTOCOL:
                log(f"  {algo}/{name}: skipped, no protocol for variant {name!r} "
                    f"(known: {', '.join(PROTOCOL)})")
    runs = plan(found, algos, variants, refs, levels)
    os.makedirs(out_dir, exist_ok=True)
    evaluations_path = os.path.join(out_dir, EVALUATIONS)
    evaluations = load_records(evaluations_path)
    done = {tuple(r[k] for k in EVALUATION_KEY) for r in evaluations}
    total = sum(len(key_sets_for(e.scenario, key_sets)) for r in runs for e in r.evaluations)
    log(f"paper-agents: {len(runs)} run(s), {total} evaluation(s), checkpoints {models_dir} -> "
        f"{out_dir}  [{jax.devices()[0].platform}]")
    start, finished = time.time(), 0
    for run in runs:
        settings = [(e, k) for e in run.evaluations for k in key_sets_for(e.scenario, key_sets)]
        todo = [(e, k) for e, k in settings
                if (run.controller, run.variant, e.scenario, e.level, e.refs, k) not in done]
        finished += len(settings) - len(todo)
        if not todo:
            log(f"  {run.controller}/{run.variant}: all done, skipped")
            continue
        policy, params, fields = agents(run, models_dir)
        replays = {}
        for e, k in todo:
            t0 = time.time()
            metrics = evaluate(policy, params, e, k, replays)
            evaluations.append({"controller": run.controller, "variant": run.variant,
                                "train_scenario": run.train_scenario, **vars(e), "key_set": k,
                                **fields, "metrics": metrics})
            write_json_atomic(evaluations_path, evaluations)
            records = summarize(evaluations)
            save_records(out_dir, records, SUMMARY_CSV_KEYS)
            finished += 1
            paper = paper_value(run.controller, fields["paper_variant"], e.scenario, e.level,
                                e.refs).get("paper_rmse")
            log(f"  [{finished}/{total}] {run.controller}/{run.variant} {e.scenario} {e.level} "
                f"{e.refs} {'replay' if k == REPLAY else f'key set {k}'}: rmse {metrics['rmse']:.4f} (paper {fmt(paper)}) "
                f"({time.time() - t0:.1f} s, {time.time() - start:.0f} s elapsed)")
        save_trajectories(out_dir, run, "paper-checkpoints", policy, params, 0)
        write_outputs(out_dir, summarize(evaluations))
    records = summarize(evaluations)
    save_records(out_dir, records, SUMMARY_CSV_KEYS)
    written = write_outputs(out_dir, records)
    log(f"wrote {out_dir}/summary.json, summary.csv, summary.md, report.md and {len(written)} "
        f"figure(s) ({time.time() - start:.0f} s)")
    return records
