"""The files a sweep writes from its records: ``summary.md`` (every table), ``summary.csv``
(one row per record) and ``report.md`` (what was run, the tables, the training costs, the
statistics across seeds and every figure, in one page). The tables come from
`experiments.tables`, the statistics from `experiments.stats`.
"""

from __future__ import annotations

import csv
import os

from experiments.paper_values import beyond_the_paper
from experiments.stats import BASELINE, across_seeds_section, with_intervals
from experiments.tables import (no_wind_tables, overrides_note, records_table,
                                robustness_tables, wind_table)

CSV_KEYS = ("controller", "variant", "train_scenario", "preset", "scenario", "level", "refs",
            "n_seeds", "rmse", "rmse_sem", "rmse_ci_low", "rmse_ci_high", "roll_rmse",
            "pitch_rmse", "fluct", "fluct_sem", "n_out_of_bounds", "paper_rmse", "paper_fluct")

INTRO = ("Avg RMSE = (roll RMSE + pitch RMSE) / 2 [rad] over 25 episodes x 2000 steps per row; "
         "fluctuation = mean |surface change| per step [rad], mean of aileron and elevator; ± is "
         "the standard error over trained seeds (for a single seed, as the PID's, under wind: "
         "the standard deviation over evaluation key sets, each mean over all key sets), CI a "
         "bootstrap 95 % interval of the seed mean; "
         "OOB = episodes that left the state bounds (counted, their steps up to the exit "
         "included).")


def beyond_paper_section(records: list) -> str:
    """Ours beyond the paper, under one heading: the paper's layouts again for the controllers
    the paper did not fly, each beside the PID flown on the same settings, then the robustness
    sweep's runs (memory variants, airframe randomisation); empty where the records have none."""
    ours = [r for r in records if beyond_the_paper(r["controller"])]
    rows = ours + [r for r in records if r["controller"] == BASELINE] if ours else []
    tables = [no_wind_tables(rows, "No wind, ours beyond the paper (values x 1e-2)"),
              wind_table(rows, "turbulence", "Turbulence, ours beyond the paper: avg RMSE, "
                                             "ours / paper"),
              wind_table(rows, "gusts", "Gusts, ours beyond the paper: avg RMSE, ours / paper"),
              robustness_tables(records)]
    tables = [t for t in tables if t]
    if not tables:
        return ""
    names = ", ".join(sorted({r["controller"] for r in ours}))
    lead = ["## Ours, beyond the paper"]
    if ours:
        lead.append(f"Controllers the paper did not fly ({names}), on its protocol, beside the "
                    f"{BASELINE.upper()} on the same settings.")
    if tables[-1].startswith("### Robustness"):
        lead.append("Memory against gusts and randomised airframes: the robustness sweep "
                    "(docs/robustness.md).")
    return "\n\n".join([lead[0], " ".join(lead[1:])] + tables)


def result_sections(records: list) -> list:
    """The paper-layout tables of the paper's controllers, the same layouts for those beyond
    the paper with the robustness sweep's runs, then every record."""
    paper = [r for r in records if not beyond_the_paper(r["controller"])]
    sections = [overrides_note(records), no_wind_tables(paper),
                wind_table(paper, "turbulence"), wind_table(paper, "gusts"),
                beyond_paper_section(records),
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


# How far a preset's numbers go, named wherever they are shown (tables, reports, figure titles):
# every preset but ``paper``, the paper's own budgets, is ours.
PRESET_LABELS = {"quick": "indicative only", "tiny": "smoke run",
                 "fast": "ours, not the paper's settings"}
_PRESET_DETAILS = {
    "quick": "budgets cut to fit a 2-core CPU and fewer seeds; the trained agents are far from "
             "converged, so compare trends, not values, with the paper.",
    "tiny": "budgets of seconds; the numbers mean nothing.",
    "fast": "each agent at its fast setting (SAC: many environments per update, smaller networks "
            "and batches, LayerNorm critics, n-step targets (20; AVP 5), batches half mirrored "
            "left-right; "
            "TD-MPC2: see docs/tdmpc2.md; PPO: the paper's), the paper's 750k environment steps "
            "per seed where the setting keeps them (docs/sac.md).",
}
PRESET_NOTES = {
    "paper": "The paper's budgets (750k environment steps) and seeds: comparable with the paper.",
    **{p: f"**{label[0].upper() + label[1:]}**: {_PRESET_DETAILS[p]}"
       for p, label in PRESET_LABELS.items()},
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
