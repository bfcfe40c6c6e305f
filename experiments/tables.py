"""The tables of sweep records, as Markdown: every record, and the paper's own layouts (Table 5,
Table 6, Figures 4 and 5 as numbers) with the paper's values beside ours, and the robustness
sweep's (ours).

Ours are mean ± SEM over trained seeds, with a percentile-bootstrap 95 % interval of the mean
(`experiments.stats`) where there are at least two seeds. The files these tables go into are
written by `experiments.reports`.
"""

from __future__ import annotations

import numpy as np

from experiments.paper_values import (GUSTS, NO_WIND, TURBULENCE, WIND_REFS, WIND_VARIANT,
                                      controller_label, paper_trained_on)
from experiments.stats import with_intervals
from x8jax.sim.wind import LEVELS
from x8jax.task.targets import REFERENCE_SETS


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


def no_wind_tables(records: list,
                   title: str = "No wind (the paper's Tables 5 and 6, values x 1e-2)") -> str:
    """Tables 5 and 6 of the paper (x 1e-2): nominal (mean of easy and medium) and hard."""
    records = [r for r in records if r["scenario"] == "nominal" and paper_trained_on(r)]
    pairs = sorted({(r["controller"], r["variant"]) for r in records
                    if r["scenario"] == "nominal"})
    if not pairs:
        return ""
    lines = [f"### {title}", "",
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


def wind_table(records: list, scenario: str, title: str | None = None) -> str:
    """Figure 4 (turbulence) or 5 (gusts) as numbers: avg RMSE per level, ours / paper."""
    rows = [r for r in records if r["scenario"] == scenario and paper_trained_on(r)]
    if not rows:
        return ""
    paper = {"turbulence": TURBULENCE, "gusts": GUSTS}[scenario]
    figure = {"turbulence": 4, "gusts": 5}[scenario]
    title = title or f"{scenario.capitalize()} (the paper's Figure {figure}): avg RMSE, ours / paper"
    lines = [f"### {title}",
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
            for refs in REFERENCE_SETS) + " |")
    for scenario, title in ROBUSTNESS_SCENARIOS:
        blocks += ["", f"{title}:", "",
                   "| controller | variant | trained on | seeds | " + " | ".join(LEVELS) + " |",
                   "|" + "---|" * (4 + len(LEVELS))]
        for run in runs:
            blocks.append(f"| {' | '.join(run)} | {seeds[run]} | " + " | ".join(
                " / ".join(robustness_cell(records, run, scenario, level, refs)
                           for refs in WIND_REFS) for level in LEVELS) + " |")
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
