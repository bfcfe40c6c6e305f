"""PNG figures in the paper's style: wind bar charts (Figures 4 and 5), trajectories (3 and 6),
learning curves. Everything reads plain arrays or sweep records, so figures can be redrawn from
saved results without rerunning anything.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from experiments.paper_values import WIND_REFS, paper_trained_on  # noqa: E402
from x8jax.sim.wind import LEVELS  # noqa: E402

BAND_DEG = 5.0


def save(fig, path: str) -> bool:
    """Lay out, write and close ``fig``; True (a figure was written)."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def wind_bars(records: list, scenario: str, path: str, label: str = "",
              error_key: str = "rmse_sem", error_label: str = "SEM") -> bool:
    """Avg RMSE per controller and wind level, easy and medium panels, error bars from each
    record's ``error_key`` (named ``error_label`` in the title), or where a record has none
    (a single seed: the PID) its spread over evaluation key sets; False if no records."""
    rows = [r for r in records if r["scenario"] == scenario and paper_trained_on(r)]
    if not rows:
        return False
    controllers = sorted({(r["controller"], r["variant"]) for r in rows})
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    width = 0.8 / max(len(controllers), 1)
    for ax, refs in zip(axes, WIND_REFS):
        for i, (controller, variant) in enumerate(controllers):
            by_level = {r["level"]: r for r in rows if r["refs"] == refs
                        and (r["controller"], r["variant"]) == (controller, variant)}
            x = np.arange(len(LEVELS)) + (i - (len(controllers) - 1) / 2) * width
            means = [by_level[lv]["rmse"] if lv in by_level else np.nan for lv in LEVELS]
            errors = [(by_level[lv].get(error_key) or by_level[lv].get("rmse_spread") or 0.0)
                      if lv in by_level else 0.0 for lv in LEVELS]
            ax.bar(x, means, width, yerr=errors, capsize=3, label=f"{controller} ({variant})")
            papers = [by_level[lv].get("paper_rmse", np.nan) if lv in by_level else np.nan
                      for lv in LEVELS]
            ax.scatter(x, papers, marker="_", s=200, color="black", zorder=3,
                       label="paper" if i == 0 else None)
        ax.set_xticks(np.arange(len(LEVELS)), LEVELS)
        ax.set_title(f"{refs} references")
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("avg RMSE [rad]")
    axes[0].legend(fontsize=8, loc="upper left", ncol=2)  # easy's bars leave its top free
    fig.suptitle(title_lines(f"{scenario}: avg RMSE by wind level (bars ours ± {error_label}; "
                             f"one seed: ± std over key sets; dashes paper)", label))
    return save(fig, path)


def title_lines(title: str, label: str) -> str:
    """``title`` with the preset's ``label`` on a line of its own, so neither is cut off."""
    return f"{title}\n{label.strip()}" if label.strip() else title


def trajectory(time_s, attitude, target, surfaces, path: str, title: str = "") -> None:
    """Roll and pitch against their reference with the +-5 deg band, and the surface positions.

    Arrays are (steps, 2) [rad]; ``time_s`` (steps,).
    """
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, i, name in ((axes[0], 0, "roll"), (axes[1], 1, "pitch")):
        ref = np.rad2deg(target[:, i])
        ax.fill_between(time_s, ref - BAND_DEG, ref + BAND_DEG, color="tab:green", alpha=0.15,
                        label="±5 deg")
        ax.plot(time_s, ref, "--", color="tab:green", label="reference")
        ax.plot(time_s, np.rad2deg(attitude[:, i]), color="tab:blue", label=name)
        ax.set_ylabel(f"{name} [deg]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[2].plot(time_s, np.rad2deg(surfaces[:, 0]), label="aileron")
    axes[2].plot(time_s, np.rad2deg(surfaces[:, 1]), label="elevator")
    axes[2].set_ylabel("surface [deg]")
    axes[2].set_xlabel("time [s]")
    axes[2].grid(alpha=0.3)
    axes[2].legend(fontsize=8)
    fig.suptitle(title)
    save(fig, path)


def learning_curves(curves: dict, path: str, ylabel: str = "evaluation avg RMSE [rad]",
                    title: str = "") -> bool:
    """``curves``: label -> (steps (n,), values (seeds, n)); mean line with a min-max band."""
    if not curves:
        return False
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (steps, values) in curves.items():
        values = np.atleast_2d(np.asarray(values, dtype=float))
        ax.plot(steps, values.mean(axis=0), label=label)
        ax.fill_between(steps, values.min(axis=0), values.max(axis=0), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def robustness_bars(records: list, path: str, label: str = "") -> bool:
    """The robustness sweep (ours): avg RMSE per level for every run (controller/variant and
    what it was trained on), under gusts and on perturbed airframes (easy and medium panels;
    the airframes' "off" is the nominal airframe), error bars the SEM over seeds; dashes the
    paper's PID and PPO under gusts. False if no run flew perturbed airframes."""
    from experiments.paper_values import GUSTS
    from experiments.tables import robustness_record, robustness_runs
    runs = robustness_runs(records)
    if not runs:
        return False
    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharey="row")
    width = 0.8 / len(runs)
    for row, scenario in enumerate(("gusts", "airframes")):
        for ax, refs in zip(axes[row], WIND_REFS):
            for i, run in enumerate(runs):
                x = np.arange(len(LEVELS)) + (i - (len(runs) - 1) / 2) * width
                found = [robustness_record(records, run, scenario, level, refs)
                         for level in LEVELS]
                controller, variant, train = run
                ax.bar(x, [np.nan if r is None else r["rmse"] for r in found], width,
                       yerr=[0.0 if r is None else r.get("rmse_sem") or r.get("rmse_spread") or 0.0
                             for r in found],
                       capsize=2, label=f"{controller}/{variant} ({train})")
            if scenario == "gusts":
                for controller, style in (("pid", "k_"), ("ppo", "r_")):
                    ax.plot(np.arange(len(LEVELS)), GUSTS[controller][refs], style,
                            markersize=30, label=f"paper {controller}")
            ax.set_xticks(np.arange(len(LEVELS)), LEVELS)
            ax.set_title(f"{scenario}, {refs} references")
            ax.grid(axis="y", alpha=0.3)
        axes[row][0].set_ylabel("avg RMSE [rad]")
    axes[0][1].legend(fontsize=7, ncol=2)
    fig.suptitle(title_lines("robustness (ours, beyond the paper): bars ours ± SEM over seeds "
                             "(one seed: ± std over key sets), dashes the paper", label))
    return save(fig, path)
