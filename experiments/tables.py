"""Tables of sweep records: every record as Markdown and CSV, and the paper's own layouts
(Table 5, Table 6, Figures 4 and 5 as numbers) with the paper's values beside ours.

Ours are mean ± SEM over trained seeds, with a percentile-bootstrap 95 % interval of the mean
(`scipy.stats.bootstrap`) where there are at least two seeds. With the optional ``rliable``
(``pip install -e ".[stats]"``) the report adds, per trained run, the interquartile mean over
seeds and settings with its stratified-bootstrap interval, and the probability of improvement
between runs flown on the same settings (Agarwal et al., NeurIPS 2021).
"""

from __future__ import annotations

import csv
import os

import numpy as np
import scipy.stats

from experiments.paper_values import (GUSTS, NO_WIND, TURBULENCE, WIND_VARIANT,
                                      controller_label, paper_trained_on)

CSV_KEYS = ("controller", "variant", "train_scenario", "preset", "scenario", "level", "refs",
            "n_seeds", "rmse", "rmse_sem", "rmse_ci_low", "rmse_ci_high", "roll_rmse",
            "pitch_rmse", "fluct", "fluct_sem", "n_out_of_bounds", "paper_rmse", "paper_fluct")
LEVELS = ("off", "light", "moderate", "severe")


def bootstrap_interval(values, n_resamples: int = 10000, seed: int = 0):
    """95 % percentile-bootstrap interval of the mean of ``values`` (`scipy.stats.bootstrap`);
    None below two values."""
    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return None
    interval = scipy.stats.bootstrap((values,), np.mean, n_resamples=n_resamples,
                                     method="percentile", rng=np.random.default_rng(seed))
    return float(interval.confidence_interval.low), float(interval.confidence_interval.high)


def with_intervals(record: dict) -> dict:
    interval = bootstrap_interval(record.get("rmse_per_seed", []))
    low, high = interval if interval else (None, None)
    return {**record, "rmse_ci_low": low, "rmse_ci_high": high}


def fmt(value, digits=4):
    return "-" if value is None else f"{value:.{digits}f}"


def fmt_mean_sem(mean, sem, digits=4):
    return fmt(mean, digits) if sem is None else f"{fmt(mean, digits)} ± {fmt(sem, digits)}"


def fmt_interval(record):
    if record.get("rmse_ci_low") is None:
        return "-"
    return f"[{record['rmse_ci_low']:.4f}, {record['rmse_ci_high']:.4f}]"


def set_text(record: dict) -> str:
    """A record's ``--set`` overrides as "k=v, ..." ("" when it has none)."""
    return ", ".join(f"{k}={v!r}" for k, v in sorted(record.get("overrides", {}).items()))


def overrides_note(records: list) -> str:
    """A line naming every run flown with ``--set`` overrides: settings of ours, not the
    paper's, which the paper-layout tables do not show beside the variant."""
    runs = sorted({(r["controller"], r["variant"], set_text(r)) for r in records
                   if r.get("overrides")})
    if not runs:
        return ""
    return ("**Ours, set with `--set` (not the paper's settings)**: "
            + "; ".join(f"{c}/{v}: {text}" for c, v, text in runs) + ".")


def records_table(records: list) -> str:
    header = ("| controller | variant | train | scenario | level | refs | seeds | avg RMSE | "
              "95 % CI | paper RMSE | roll | pitch | fluct | paper fluct | OOB |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in map(with_intervals, records):
        lines.append(
            f"| {r['controller']} | {r['variant']}"
            + (f" (set: {set_text(r)})" if r.get("overrides") else "")
            + f" | {r['train_scenario']} | {r['scenario']} | {r['level']} | {r['refs']} | "
            f"{r['n_seeds']} | "
            f"{fmt_mean_sem(r['rmse'], r.get('rmse_sem'))} | {fmt_interval(r)} | "
            f"{fmt_mean_sem(r.get('paper_rmse'), r.get('paper_rmse_sem'))} | "
            f"{fmt(r['roll_rmse'])} | {fmt(r['pitch_rmse'])} | "
            f"{fmt_mean_sem(r['fluct'], r.get('fluct_sem'), 5)} | {fmt(r.get('paper_fluct'), 5)} | "
            f"{r['n_out_of_bounds']} |")
    return "\n".join(lines)


def find(records, **match):
    for r in records:
        if all(r.get(k) == v for k, v in match.items()):
            return r
    return None


def nominal_cell(records, controller, variant, metric="rmse"):
    """Ours for the paper's "nominal" column: mean of easy and medium, per seed, then mean ± SEM."""
    easy = find(records, controller=controller, variant=variant, scenario="nominal", refs="easy")
    medium = find(records, controller=controller, variant=variant, scenario="nominal",
                  refs="medium")
    if easy is None or medium is None:
        return None, None
    a = np.asarray(easy.get(f"{metric}_per_seed", [easy[metric]]))
    b = np.asarray(medium.get(f"{metric}_per_seed", [medium[metric]]))
    per_seed = (a + b) / 2 if a.shape == b.shape else np.array([(a.mean() + b.mean()) / 2])
    sem = float(per_seed.std(ddof=1) / np.sqrt(per_seed.size)) if per_seed.size > 1 else None
    return float(per_seed.mean()), sem


def paper_nominal(controller, variant, index):
    row = NO_WIND.get((controller, variant))
    if row is None:
        return None
    return (row["easy"][index] + row["medium"][index]) / 2


def percent(value, sem=None):
    if value is None:
        return "-"
    return f"{100 * value:.2f}" + ("" if sem is None else f" ± {100 * sem:.2f}")


def no_wind_tables(records: list) -> str:
    """Tables 5 and 6 of the paper (x 1e-2): nominal (mean of easy and medium) and hard."""
    records = [r for r in records if r["scenario"] == "nominal" and paper_trained_on(r)]
    pairs = sorted({(r["controller"], r["variant"]) for r in records
                    if r["scenario"] == "nominal"})
    if not pairs:
        return ""
    lines = ["### No wind (the paper's Tables 5 and 6, values x 1e-2)", "",
             "| controller | variant | seeds | nominal RMSE | paper | hard RMSE | paper | "
             "nominal fluct | paper | hard fluct | paper |", "|" + "---|" * 11]
    for controller, variant in pairs:
        hard = find(records, controller=controller, variant=variant, scenario="nominal",
                    refs="hard")
        nominal, nominal_sem = nominal_cell(records, controller, variant)
        fluct, _ = nominal_cell(records, controller, variant, "fluct")
        paper = NO_WIND.get((controller, variant), {})
        lines.append(
            f"| {controller_label(controller)} | {variant} | "
            f"{hard['n_seeds'] if hard else '-'} | "
            f"{percent(nominal, nominal_sem)} | {percent(paper_nominal(controller, variant, 0))} | "
            f"{percent(hard['rmse'], hard.get('rmse_sem')) if hard else '-'} | "
            f"{percent(paper['hard'][0], paper['hard'][1]) if paper else '-'} | "
            f"{percent(fluct)} | {percent(paper_nominal(controller, variant, 2))} | "
            f"{percent(hard['fluct']) if hard else '-'} | "
            f"{percent(paper['hard'][2]) if paper else '-'} |")
    return "\n".join(lines)


def wind_table(records: list, scenario: str) -> str:
    """Figure 4 (turbulence) or 5 (gusts) as numbers: avg RMSE per level, ours / paper."""
    rows = [r for r in records if r["scenario"] == scenario and paper_trained_on(r)]
    if not rows:
        return ""
    paper = {"turbulence": TURBULENCE, "gusts": GUSTS}[scenario]
    figure = {"turbulence": 4, "gusts": 5}[scenario]
    lines = [f"### {scenario.capitalize()} (the paper's Figure {figure}): avg RMSE, ours / paper",
             "", "| controller | variant | refs | " + " | ".join(LEVELS) + " |",
             "|" + "---|" * (3 + len(LEVELS))]
    for controller, variant, refs in sorted({(r["controller"], r["variant"], r["refs"])
                                             for r in rows}):
        cells = []
        for i, level in enumerate(LEVELS):
            r = find(rows, controller=controller, variant=variant, refs=refs, level=level)
            ours = fmt_mean_sem(r["rmse"], r.get("rmse_sem") or r.get("rmse_spread")) if r else "-"
            theirs = r.get("paper_rmse") if r else None  # as recorded, else the paper's row
            if theirs is None and WIND_VARIANT.get(controller) == variant:
                theirs = paper.get(controller, {}).get(refs, (None,) * 4)[i]
            cells.append(f"{ours} / {fmt(theirs)}")
        lines.append(f"| {controller_label(controller)} | {variant} | {refs} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


ROBUSTNESS_SCENARIOS = (("gusts", "Gusts"), ("turbulence", "Turbulence"),
                        ("airframes", "Perturbed airframes (level = spread: light 0.5, moderate "
                                      "1.0 = the training ranges, severe 1.5; off = nominal)"))


def robustness_runs(records: list) -> list:
    """(controller, variant, trained on) of every run flown on perturbed airframes, PID first."""
    runs = {(r["controller"], r["variant"], r["train_scenario"]) for r in records
            if r["scenario"] == "airframes"}
    return sorted(runs, key=lambda run: (run[0] != "pid", run))


def robustness_record(records, run, scenario, level, refs):
    """A run's record of one setting (None if not flown); airframes at "off" are its no-wind
    record."""
    if scenario == "airframes" and level == "off":
        scenario = "nominal"
    return find(records, controller=run[0], variant=run[1], train_scenario=run[2],
                scenario=scenario, level=level, refs=refs)


def robustness_cell(records, run, scenario, level, refs):
    """Ours for one setting, mean ± SEM (one seed: ± std over key sets)."""
    r = robustness_record(records, run, scenario, level, refs)
    return "-" if r is None else fmt_mean_sem(r["rmse"], r.get("rmse_sem") or r.get("rmse_spread"),
                                              3)


def robustness_tables(records: list) -> str:
    """The robustness sweep (ours): per run and setting the avg RMSE, easy / medium
    references, with the paper's PID and PPO (CAPS, trained on the wind's mix) beside."""
    runs = robustness_runs(records)
    if not runs:
        return ""
    seeds = {run: (find(records, controller=run[0], variant=run[1], train_scenario=run[2]) or
                   {}).get("n_seeds", "-") for run in runs}
    blocks = ["### Robustness (ours, beyond the paper): avg RMSE, easy / medium references", "",
              "Variants: `caps` the paper's MLP with CAPS, `hist-caps` the last 8 observations "
              "stacked, `gru-caps` a GRU; trained on no wind (`nominal`), the gust mix "
              "(`gusts_mix`) or randomised airframes (`airframe_mix`, x8jax.sim.airframes).", "",
              "No wind, nominal airframe:", "",
              "| controller | variant | trained on | seeds | easy | medium | hard |",
              "|---|---|---|---|---|---|---|"]
    for run in runs:
        blocks.append(f"| {' | '.join(run)} | {seeds[run]} | " + " | ".join(
            robustness_cell(records, run, "nominal", "off", refs)
            for refs in ("easy", "medium", "hard")) + " |")
    for scenario, title in ROBUSTNESS_SCENARIOS:
        blocks += ["", f"{title}:", "",
                   "| controller | variant | trained on | seeds | " + " | ".join(LEVELS) + " |",
                   "|" + "---|" * (4 + len(LEVELS))]
        for run in runs:
            blocks.append(f"| {' | '.join(run)} | {seeds[run]} | " + " | ".join(
                " / ".join(robustness_cell(records, run, scenario, level, refs)
                           for refs in ("easy", "medium")) for level in LEVELS) + " |")
        paper = {"gusts": GUSTS, "turbulence": TURBULENCE}.get(scenario)
        for controller in ("pid", "ppo") if paper else ():
            values = paper[controller]
            trained = controller != "pid"
            blocks.append(f"| paper {controller} | {WIND_VARIANT[controller]} | "
                          f"{scenario + '_mix' if trained else '-'} | {5 if trained else '-'} | "
                          + " | ".join(
                              f"{values['easy'][i]:.3f} / {values['medium'][i]:.3f}"
                              for i in range(len(LEVELS))) + " |")
    return "\n".join(blocks)


INTRO = ("Avg RMSE = (roll RMSE + pitch RMSE) / 2 [rad] over 25 episodes x 2000 steps per row; "
         "fluctuation = mean |surface change| per step [rad], mean of aileron and elevator; ± is "
         "the standard error over trained seeds (for a single seed, as the PID's, under wind: "
         "the standard deviation over evaluation key sets, each mean over all key sets), CI a "
         "bootstrap 95 % interval of the seed mean; "
         "OOB = episodes that left the state bounds (counted, their steps up to the exit "
         "included).")


def result_sections(records: list) -> list:
    """The paper-layout tables that the records fill, then every record."""
    sections = [overrides_note(records), no_wind_tables(records),
                wind_table(records, "turbulence"), wind_table(records, "gusts"),
                robustness_tables(records),
                "### Every record\n\n" + records_table(records)]
    return [s for s in sections if s]


def presets_note(records: list) -> str:
    """A line per preset of the records with its note (a report names its one preset in its
    heading; summary.md names them here, so a `fast` table is labelled as ours)."""
    presets = sorted({r["preset"] for r in records if r.get("preset")})
    return "\n\n".join(f"Preset `{p}`: {PRESET_NOTES.get(p, '')}".rstrip() for p in presets)


def write_markdown(records: list, path: str) -> None:
    sections = [presets_note(records), INTRO] + result_sections(records)
    with open(path, "w") as f:
        f.write("# Results\n\n" + "\n\n".join(s for s in sections if s) + "\n")


PRESET_NOTES = {
    "paper": "The paper's budgets (750k environment steps) and seeds: comparable with the paper.",
    "quick": "**Indicative only**: budgets cut to fit a 2-core CPU and fewer seeds; the trained "
             "agents are far from converged, so compare trends, not values, with the paper.",
    "tiny": "**Smoke run**: budgets of seconds; the numbers mean nothing.",
    "fast": "**Ours, not the paper's settings**: each agent at its fast setting (SAC: many "
            "environments per update, smaller networks and batches, LayerNorm critics, n-step "
            "targets, batches half mirrored left-right; TD-MPC2: see docs/tdmpc2.md; PPO: the "
            "paper's), the paper's 750k "
            "environment steps per seed where the setting keeps them (docs/sac.md).",
}


def training_table(records: list) -> str:
    """One row per trained run: seeds, budget, wall time and throughput of its training."""
    rows, seen = [], set()
    for r in records:
        key = (r["controller"], r["variant"], r["train_scenario"], r.get("config_id"))
        if r.get("train_seconds") is None or key in seen:
            continue
        seen.add(key)
        steps = r.get("train_env_steps", r.get("train_steps"))
        rate = r.get("train_env_steps_per_s")
        rows.append(f"| {r['controller']} | {r['variant']} | {r['train_scenario']} | "
                    f"{r['n_seeds']} | {steps:,} | {r['train_seconds']:.0f} | "
                    f"{'-' if rate is None else f'{rate:,.0f}'} | {r.get('train_devices', '-')} | "
                    f"{r.get('config_id', '-')} |")
    if not rows:
        return ""
    return ("### Training runs\n\n| controller | variant | trained on | seeds | env steps per "
            "seed | seconds | env-steps/s (all seeds) | devices | config |\n"
            "|---|---|---|---|---|---|---|---|---|\n" + "\n".join(rows))


def seed_score_matrices(records: list) -> dict:
    """Per run (controller/variant, trained on; its config) the RMSE of every seed (rows) on
    every setting it flew (columns, sorted), for runs with the same number of seeds on each."""
    runs = {}
    for r in records:
        name = f"{r['controller']}/{r['variant']} ({r['train_scenario']})"
        runs.setdefault((name, r.get("config_id")), {})[(r["scenario"], r["level"], r["refs"])] = (
            r.get("rmse_per_seed") or [r["rmse"]])
    matrices = {}
    for (name, _), settings in sorted(runs.items()):
        columns = [settings[k] for k in sorted(settings)]
        if len({len(c) for c in columns}) == 1:
            matrices[name] = (tuple(sorted(settings)), np.asarray(columns, dtype=float).T)
    return matrices


def across_seeds_section(records: list, reps: int = 2000, seed: int = 0) -> str:
    """Interquartile mean of the RMSE over seeds and settings per run, with rliable's
    stratified-bootstrap 95 % interval, and the probability of improvement (a lower RMSE)
    between runs flown on the same settings; empty without ``rliable`` installed."""
    try:
        from rliable import library, metrics
    except ImportError:
        return ""
    matrices = seed_score_matrices(records)
    if not matrices:
        return ""
    # rliable 1.2 resamples with numpy's global generator (its random_state is not used for
    # that): seed it for a reproducible report, and give the caller's state back
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        point, interval = library.get_interval_estimates(
            {name: m for name, (_, m) in matrices.items()},
            lambda m: np.array([metrics.aggregate_iqm(m)]), reps=reps)
    finally:
        np.random.set_state(saved)
    lines = ["### Across seeds (rliable)", "",
             "Interquartile mean of the avg RMSE over seeds x settings, with a stratified "
             "bootstrap 95 % interval (Agarwal et al., 2021); P(A better than B): the "
             "probability that a seed of A flies a setting with a lower RMSE than a seed of B, "
             "averaged over the settings both flew.", "",
             "| run | settings | seeds | IQM avg RMSE | 95 % CI |", "|---|---|---|---|---|"]
    for name, (settings, m) in matrices.items():
        low, high = interval[name][:, 0]
        lines.append(f"| {name} | {len(settings)} | {m.shape[0]} | {point[name][0]:.4f} | "
                     f"[{low:.4f}, {high:.4f}] |")
    pairs = [(a, b) for a in matrices for b in matrices
             if a < b and matrices[a][0] == matrices[b][0]]
    if pairs:
        lines += ["", "| A | B | P(A better than B) |", "|---|---|---|"]
        for a, b in pairs:  # RMSE: lower is better, so improvement compares negated scores
            p = metrics.probability_of_improvement(-matrices[a][1], -matrices[b][1])
            lines.append(f"| {a} | {b} | {p:.2f} |")
    return "\n".join(lines)


def write_report(records: list, path: str, sweep: str, preset: str, figure_paths: list,
                 heading: str | None = None, sections: list | None = None) -> None:
    """report.md: what was run, the tables, the training costs and every figure, in one page.

    ``heading`` replaces the title and preset note, ``sections`` (Markdown strings) the
    paper-layout tables, for reports of something other than a sweep."""
    import platform
    import time
    import jax
    from x8jax.agents.sharding import describe
    device = jax.devices()[0]
    kind = lambda f: ("bars" if f.endswith("_bars.png") else
                      "learning" if os.path.basename(f).startswith("learning_") else "trajectory")
    groups = [("Bar charts (wind: the paper's Figures 4 and 5; robustness: ours)", "bars"), ("Learning curves", "learning"),
              ("Trajectories (Figures 3 and 6)", "trajectory")]
    figures = []
    for title, name in groups:
        chosen = [f for f in figure_paths if kind(f) == name]
        if chosen:
            figures.append(f"### {title}\n\n" + "\n\n".join(
                f"![{os.path.basename(f)}]({f})" for f in chosen))
    heading = heading or (f"Report: sweep `{sweep}`, preset `{preset}`\n\n"
                          f"{PRESET_NOTES.get(preset, '')}")
    header = (f"# {heading}\n\n"
              f"Written {time.strftime('%Y-%m-%d %H:%M:%S %Z')} on {platform.node()} "
              f"({os.cpu_count()} CPUs, jax {jax.__version__}, {device.platform}: "
              f"{device.device_kind}; training split over up to {describe()}); "
              f"{len(records)} record(s). Paper values are from "
              f"Olivares et al. (2024).\n\n{INTRO}")
    sections = result_sections(records)[:-1] if sections is None else sections
    body = (sections + [training_table(records), across_seeds_section(records)] + figures
            + ["Every record, with its bootstrap interval and roll/pitch split: `summary.md`, "
               "`summary.csv` and `summary.json`."])
    with open(path, "w") as f:
        f.write(header + "\n\n" + "\n\n".join(b for b in body if b) + "\n")


def write_csv(records: list, path: str, keys=CSV_KEYS) -> None:
    """One row per record, columns ``keys``."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        writer.writeheader()
        for r in map(with_intervals, records):
            writer.writerow({k: r.get(k) for k in keys})
