"""The statistics of the reports: a percentile-bootstrap 95 % interval of the seed mean
(`scipy.stats.bootstrap`) where a record has at least two seeds, and, with the optional
``rliable`` (``pip install -e ".[stats]"``), per trained run the interquartile mean over seeds
and settings with its stratified-bootstrap interval, and the probability of improvement between
runs flown on the same settings (Agarwal et al., NeurIPS 2021).
"""

from __future__ import annotations

import numpy as np
import scipy.stats

from experiments.paper_values import beyond_the_paper, paper_trained_on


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


# The paper's question is whether model-based RL (its TD-MPC2) beats model-free RL and the PID.
MODEL_BASED = ("tdmpc2",)
# Each setting's RMSE is divided by the paper's baseline's there, so that easy and hard settings
# weigh alike in an aggregate (rliable's per-task normalisation); the PID flies every setting.
BASELINE = "pid"
SCENARIO_ORDER = ("nominal", "turbulence", "gusts", "airframes")
SCENARIO_TITLES = {"nominal": "No wind", "turbulence": "Turbulence", "gusts": "Gusts",
                   "airframes": "Perturbed airframes"}


def run_name(record: dict) -> str:
    return f"{record['controller']}/{record['variant']} ({record['train_scenario']})"


def controller_of(name: str) -> str:
    """The controller of a `run_name` (or of its config-id label)."""
    return name.split("/", 1)[0]


def ours_runs(records: list) -> dict:
    """Per scenario, the `run_name`s flown there otherwise than the paper flew: controllers
    beyond the paper, variants of ours and trainings on another scenario (the robustness
    sweep's)."""
    ours = {}
    for r in records:
        if beyond_the_paper(r["controller"]) or not paper_trained_on(r):
            ours.setdefault(r["scenario"], set()).add(run_name(r))
    return ours


def is_ours(label: str, ours: set) -> bool:
    """Whether a matrix label (a `run_name`, with " [config id]" where it has two) is ours."""
    return label.split(" [", 1)[0] in ours


def baseline_rmse(records: list, controller: str = BASELINE) -> dict:
    """(scenario, level, refs) -> the RMSE of ``controller``'s one model there."""
    return {(r["scenario"], r["level"], r["refs"]): r["rmse"] for r in records
            if r["controller"] == controller and r.get("n_seeds", 1) == 1}


def seed_score_matrices(records: list, baseline: dict | None = None) -> dict:
    """Per scenario, per run (controller/variant, trained on): the RMSE of every seed (rows) on
    every setting (level, refs) of that scenario it flew (columns, sorted), for runs with the
    same number of seeds on each; divided by ``baseline``'s RMSE on the setting where the
    scenario's every setting has one. A run flown under two config ids is named with its id."""
    baseline = baseline or {}
    covered = {}
    for r in records:
        covered.setdefault(r["scenario"], set()).add((r["scenario"], r["level"], r["refs"]))
    runs = {}
    for r in records:
        setting = (r["scenario"], r["level"], r["refs"])
        scale = (baseline[setting] if covered[r["scenario"]] <= baseline.keys() else 1.0)
        key = (r["scenario"], run_name(r), r.get("config_id"))
        runs.setdefault(key, {})[(r["level"], r["refs"])] = (
            np.asarray(r.get("rmse_per_seed") or [r["rmse"]], dtype=float) / scale)
    ids = {}
    for scenario, name, config_id in runs:
        ids.setdefault((scenario, name), set()).add(config_id)
    matrices = {}
    for (scenario, name, config_id), settings in sorted(
            runs.items(), key=lambda item: tuple(map(str, item[0]))):
        columns = [settings[k] for k in sorted(settings)]
        if len({len(c) for c in columns}) != 1:
            continue
        label = name if len(ids[scenario, name]) == 1 else f"{name} [{config_id}]"
        matrices.setdefault(scenario, {})[label] = (tuple(sorted(settings)),
                                                    np.asarray(columns, dtype=float).T)
    order = {s: i for i, s in enumerate(SCENARIO_ORDER)}
    return dict(sorted(matrices.items(), key=lambda item: (order.get(item[0], len(order)),
                                                           item[0])))


def interval_estimates(matrices: dict, reps: int, seed: int) -> tuple:
    """rliable's IQM point estimates and stratified-bootstrap 95 % intervals per run."""
    from rliable import library, metrics
    # rliable 1.2 resamples with numpy's global generator (its random_state is not used for
    # that): seed it afresh for each run, so that a run's interval is the same whatever other
    # runs the folder holds, and give the caller's state back
    saved = np.random.get_state()
    point, interval = {}, {}
    try:
        for name, (_, m) in matrices.items():
            np.random.seed(seed)
            p, i = library.get_interval_estimates(
                {name: m}, lambda m: np.array([metrics.aggregate_iqm(m)]), reps=reps)
            point.update(p)
            interval.update(i)
    finally:
        np.random.set_state(saved)
    return point, interval


def model_based_verdict(matrices: dict, point: dict, interval: dict, ours: set) -> str:
    """One line per model-based run of a scenario flown as the paper flew it: its IQM against
    the best run's of the paper's other controllers (the runs in ``ours`` left out: the paper's
    question is its model-based against its model-free RL and the PID) flown on the same
    settings, whether their intervals overlap, and P(better)."""
    from rliable import metrics
    lines = []
    for name, (settings, m) in matrices.items():
        if controller_of(name) not in MODEL_BASED or is_ours(name, ours):
            continue
        others = [o for o, (s, _) in matrices.items() if s == settings
                  and controller_of(o) not in MODEL_BASED and not is_ours(o, ours)]
        if not others:
            continue
        best = min(others, key=lambda o: point[o][0])
        low, high = interval[name][:, 0]
        best_low, best_high = interval[best][:, 0]
        if high < best_low:
            verdict = "better: its interval lies below"
        elif low > best_high:
            verdict = "worse: its interval lies above"
        else:
            verdict = "not separated: the intervals overlap"
        p = metrics.probability_of_improvement(-m, -matrices[best][1])
        lines.append(f"- **{name}** against the best of the paper's other controllers, "
                     f"{best}: IQM {point[name][0]:.3f} "
                     f"[{low:.3f}, {high:.3f}] against {point[best][0]:.3f} "
                     f"[{best_low:.3f}, {best_high:.3f}], {verdict}; P(better) = {p:.2f}.")
    return "\n".join(lines)


def scenario_block(scenario: str, matrices: dict, reps: int, seed: int,
                   ours: set = frozenset()) -> list:
    """One scenario's IQM table (the runs in ``ours`` labelled so), its P(A better than B)
    matrix and the model-based verdict."""
    from rliable import metrics
    point, interval = interval_estimates(matrices, reps, seed)
    names = list(matrices)
    all_ours = all(is_ours(name, ours) for name in names)  # a scenario the paper did not fly
    lines = [f"#### {SCENARIO_TITLES.get(scenario, scenario)}"
             + (" (ours, beyond the paper)" if all_ours else ""), "",
             "| # | run | settings | seeds | IQM | 95 % CI |", "|---|---|---|---|---|---|"]
    for i, name in enumerate(names, 1):
        settings, m = matrices[name]
        low, high = interval[name][:, 0]
        shown = (f"{name}, ours beyond the paper" if is_ours(name, ours) and not all_ours
                 else name)
        lines.append(f"| {i} | {shown} | {len(settings)} | {m.shape[0]} | {point[name][0]:.3f} | "
                     f"[{low:.3f}, {high:.3f}] |")
    if len(names) > 1:
        lines += ["", "P(row better than column), over the settings both flew (- where they "
                  "flew different settings):", "",
                  "| # | " + " | ".join(map(str, range(1, len(names) + 1))) + " |",
                  "|---|" + "---|" * len(names)]
        for i, a in enumerate(names, 1):
            cells = []
            for b in names:
                if a == b or matrices[a][0] != matrices[b][0]:
                    cells.append("-")
                else:  # RMSE: lower is better, so improvement compares negated scores
                    cells.append(f"{metrics.probability_of_improvement(-matrices[a][1], -matrices[b][1]):.2f}")
            lines.append(f"| {i} | " + " | ".join(cells) + " |")
    verdict = model_based_verdict(matrices, point, interval, ours)
    return lines + (["", verdict] if verdict else [])


def across_seeds_section(records: list, reps: int = 2000, seed: int = 0) -> str:
    """Per scenario, the interquartile mean of each run's RMSE over seeds and settings with
    rliable's stratified-bootstrap 95 % interval, the probability of improvement (a lower RMSE)
    between runs flown on the same settings, and how each model-based run stands against the
    best of the rest; empty without ``rliable`` installed."""
    try:
        import rliable  # noqa: F401
    except ImportError:
        return ""
    baseline = baseline_rmse(records)
    by_scenario = seed_score_matrices(records, baseline)
    if not by_scenario:
        return ""
    lines = ["### Across seeds (rliable)", "",
             "Per scenario, the interquartile mean over seeds x settings of the avg RMSE "
             f"divided by the {BASELINE.upper()}'s on the same setting (where the {BASELINE.upper()} "
             "flew them all; else the avg RMSE itself), so that easy and hard settings weigh "
             "alike: below 1 flies better than it. With a "
             "stratified bootstrap 95 % interval (Agarwal et al., 2021); a run of one model "
             "(the PID) has no spread over seeds, so its interval is its value. P(A better than "
             "B): the probability that a seed of A flies a setting with a lower RMSE than a "
             f"seed of B, averaged over the settings. Model-based: {', '.join(MODEL_BASED)}."]
    ours = ours_runs(records)
    for scenario, matrices in by_scenario.items():
        lines += [""] + scenario_block(scenario, matrices, reps, seed, ours.get(scenario, set()))
    return "\n".join(lines)
