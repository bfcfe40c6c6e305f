"""Markdown tables of sweep records with the paper's values beside ours."""

from __future__ import annotations


def fmt(value, digits=4):
    if value is None:
        return "-"
    return f"{value:.{digits}f}"


def fmt_mean_sem(mean, sem, digits=4):
    return fmt(mean, digits) if sem is None else f"{fmt(mean, digits)} ± {fmt(sem, digits)}"


def markdown_table(records: list) -> str:
    header = ("| controller | variant | train | scenario | level | refs | seeds | avg RMSE | "
              "paper RMSE | roll | pitch | fluct | paper fluct | OOB |")
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for r in records:
        lines.append(
            f"| {r['controller']} | {r['variant']} | {r['train_scenario']} | {r['scenario']} | "
            f"{r['level']} | {r['refs']} | {r['n_seeds']} | "
            f"{fmt_mean_sem(r['rmse'], r.get('rmse_sem'))} | "
            f"{fmt_mean_sem(r.get('paper_rmse'), r.get('paper_rmse_sem'))} | "
            f"{fmt(r['roll_rmse'])} | {fmt(r['pitch_rmse'])} | "
            f"{fmt_mean_sem(r['fluct'], r.get('fluct_sem'), 5)} | {fmt(r.get('paper_fluct'), 5)} | "
            f"{r['n_out_of_bounds']} |")
    return "\n".join(lines)


def write_markdown(records: list, path: str) -> None:
    text = ("# Results\n\nAvg RMSE = (roll RMSE + pitch RMSE) / 2 [rad] over 25 episodes x 2000 "
            "steps per row; fluctuation = mean |surface change| per step [rad], mean of aileron "
            "and elevator; ± is the standard error over trained seeds; OOB = episodes that left "
            "the state bounds (counted, their steps up to the exit included).\n\n"
            + markdown_table(records) + "\n")
    with open(path, "w") as f:
        f.write(text)
