"""Estimated wall time of a sweep's runs, from throughputs measured on this project's machines.

``MEASURED[(platform, controller, preset)]`` holds what one run of that kind cost where it was
measured: the aggregate training rate (env-steps/s over all seeds, updates and planning
included, at the preset's seed count), the seconds to compile before training starts, and
the seconds per evaluation setting (25 targets x 2000 steps for every seed). A run's estimate is
``compile + steps x seeds / rate + evaluations x per-evaluation``; runs with no measurement for
the current platform say so instead of guessing. Where each figure comes from is noted beside it.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Cost:
    rate: float | None  # aggregate training env-steps/s (None: nothing to train)
    compile_s: float
    eval_s: float  # per evaluation setting
    source: str


# 2-core x86_64 CPU, jax 0.10.2, float32, 2026-12-14 (shared with other jobs: upper bounds).
# Before 0.2.4 the sweeps trained on one CPU device; on two (the default since, one per core)
# the rows measured before run 1.25-1.7x as fast (docs/scaling.md), so they are upper bounds.
CPU = "2-core x86_64 CPU"
MEASURED = {
    ("cpu", "pid", "any"): Cost(None, 4.0, 0.1, "run pid"),
    ("cpu", "ppo", "tiny"): Cost(13_000, 25.0, 3.0, "run nominal --preset tiny, 1 seed"),
    ("cpu", "ppo", "quick"): Cost(35_000, 25.0, 2.0, "run paper --preset quick, 2 seeds"),
    ("cpu", "ppo", "paper"): Cost(19_089, 30.0, 3.0, "run nominal --preset paper, 5 seeds"),
    ("cpu", "sac", "tiny"): Cost(1_967, 28.0, 6.0, "run nominal --preset tiny, 1 seed"),
    ("cpu", "sac", "quick"): Cost(1_300, 25.0, 2.0, "run paper --preset quick, 2 seeds"),
    # 2026-12-21, nothing else running (96 with another job beside it).
    ("cpu", "sac", "paper"): Cost(140, 60.0, 6.0, "benchmarks.train_throughput, 5 seeds"),
    ("cpu", "tdmpc2", "quick"): Cost(200, 60.0, 16.0, "run paper --preset quick, 1 seed"),
    # One seed measured (benchmarks.tdmpc2_train --preset paper --steps 300: 0.67 s per online
    # step unloaded; tdmpc2_latency: 0.40 s per plan); more seeds, and the evaluation's 5 x 25
    # episodes per plan call, scaled linearly (the CPU is compute-bound).
    ("cpu", "tdmpc2", "paper"): Cost(1.49, 120.0, 0.40 * 2000 * 125, "tdmpc2_train, 1 seed"),
    # 2026-12-15, the same CPU under heavy load (load average 8-16): upper bounds.
    ("cpu", "ppo", "fast"): Cost(19_089, 30.0, 3.0, "the paper preset's figure (same settings)"),
    # 2026-12-23, 0.2.6 (row L: 2 CPU devices, 20-step targets), from a clean clone, nothing
    # else running: 851 s in all.
    ("cpu", "sac", "fast"): Cost(4_716, 45.0, 2.5,
                                 "run nominal --algos sac --preset fast, 5 seeds"),
    # 2026-12-25, 0.3.0 + the prior's std floor, 2 CPU devices, nothing else running (paper-fast
    # part 4): 768 s of training at 2,805 env-steps/s, the first call at ~70 s, 67-81 s per
    # no-wind evaluation of 5 seeds. On 2026-12-24 the same CPU took 1,136 s and 133 s: its
    # speed moves by up to 1.5x between days.
    ("cpu", "tdmpc2", "fast"): Cost(2_805, 70.0, 72.0,
                                    "run paper --algos tdmpc2 --preset fast, 5 seeds"),
    ("cpu", "apg", "fast"): Cost(40_000, 320.0, 3.0,
                                 "docs/results/2026-12-22-differentiable.md, 5 seeds"),
    ("cpu", "lqr", "any"): Cost(None, 20.0, 0.1, "run nominal --algos lqr"),
    ("cpu", "mppi-oracle", "any"): Cost(None, 60.0, 180.0,
                                        "paper planner, 25 targets x 2000 steps per setting"),
}


def estimate(platform: str, controller, variant: str, preset: str, train_params, n_seeds: int,
             n_evals: int):
    """``(seconds or None, text)`` for one run on ``platform``."""
    cost = MEASURED.get((platform, controller.name, preset if controller.trained else "any"))
    if cost is None:
        return None, f"not measured on {platform}"
    from experiments.controllers import budget, make_setup
    steps = budget(controller, make_setup(controller, variant, preset, train_params, n_seeds))
    train_s = 0.0 if cost.rate is None else steps * n_seeds / cost.rate
    seconds = cost.compile_s + train_s + n_evals * cost.eval_s
    return seconds, f"~{format_seconds(seconds)}"


def format_seconds(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    if seconds < 172_800:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86_400:.0f} days"
