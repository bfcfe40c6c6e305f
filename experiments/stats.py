"""The statistics of the reports: a percentile-bootstrap 95 % interval of the seed mean
(`scipy.stats.bootstrap`) where a record has at least two seeds, and, with the optional
``rliable`` (``pip install -e ".[stats]"``), per trained run the interquartile mean over seeds
and settings with its stratified-bootstrap interval, and the probability of improvement between
runs flown on the same settings (Agarwal et al., NeurIPS 2021).
"""

from __future__ import annotations

import numpy as np
import scipy.stats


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
