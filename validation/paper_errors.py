"""The paper's own agents flown in x8jax, against the paper: the signed errors of an
``experiments paper-agents`` run's records, summarised per controller, variant and scenario.
Here, below `experiments`, so that the validation report and the run's own report share it."""

from __future__ import annotations

import numpy as np

from x8jax.sim.wind import LEVELS
from x8jax.task.targets import REFERENCE_SETS, WIND_REFERENCE_SETS

# The settings each scenario's mean signed error is taken over: (levels, reference sets).
ERROR_SETTINGS = {"nominal": (("off",), REFERENCE_SETS),
                  **{s: (LEVELS[1:], WIND_REFERENCE_SETS) for s in ("turbulence", "gusts")}}


def signed_percent(value) -> str:
    return "-" if value is None else f"{100 * value:+.2f} %"


def error_table(records: list) -> str:
    """Per (controller, variant, scenario): the mean and the largest signed error against the
    paper over `ERROR_SETTINGS` (no wind: easy/medium/hard; wind: light/moderate/severe x
    easy/medium), of the key sets' mean and of the replay, and how many settings were flown."""
    groups = {}
    for r in records:
        levels, refs = ERROR_SETTINGS[r["scenario"]]
        if r["rmse_rel_error"] is not None and r["level"] in levels and r["refs"] in refs:
            groups.setdefault((r["controller"], r["variant"], r["scenario"]), []).append(r)
    if not groups:
        return ""
    lines = ["| controller | variant | scenario | over | settings flown | mean signed error | "
             "largest |error| | replayed: mean signed error | largest |error| |",
             "|" + "---|" * 9]
    for (controller, variant, scenario), rows in groups.items():
        levels, refs = ERROR_SETTINGS[scenario]
        over = "/".join(refs) if scenario == "nominal" else f"{'/'.join(levels)} x {'/'.join(refs)}"
        cells = []
        for name in ("rmse_rel_error", "replay_rel_error"):
            errors = [r[name] for r in rows if r.get(name) is not None]
            cells += ([signed_percent(np.mean(errors)), f"{100 * max(map(abs, errors)):.2f} %"]
                      if errors else ["-", "-"])
        lines.append(f"| {controller} | {variant} | {scenario} | {over} | {len(rows)} of "
                     f"{len(levels) * len(refs)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
