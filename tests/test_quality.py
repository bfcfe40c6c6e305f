"""Trained quality at a budget that means something: each agent's command as a user types it,
5 seeds, its no-wind means against the paper's Table 5 (mean + 2 SEM over the paper's seeds).

Slow tier: minutes per agent (PPO `paper` about 2-4, SAC `fast` about 14 on a 2-core CPU). Each
runs in its own process, as a user's run does, so it uses every CPU core the way the command
line does. TD-MPC2 `fast` joins once it is cheap enough to fit CI (docs/tdmpc2.md).
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from experiments.paper_values import NO_WIND, TABLE5_NOMINAL

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.slow


def sweep_records(tmp_path, algo: str, preset: str) -> dict:
    """Train and evaluate ``algo``'s base variant on the no-wind sets, 5 seeds: ``{refs: record}``."""
    out = tmp_path / f"{algo}-{preset}"
    command = [sys.executable, "-m", "experiments", "run", "nominal", "--algos", algo,
               "--variants", "base", "--preset", preset, "--seeds", "5", "--out", str(out)]
    done = subprocess.run(command, cwd=ROOT, env={**os.environ, "PYTHONPATH": ROOT},
                          capture_output=True, text=True, timeout=3000)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    records = json.loads((out / "summary.json").read_text())
    return {r["refs"]: r for r in records if r["controller"] == algo}


def assert_within_the_papers_bars(algo: str, records: dict):
    """Nominal (the mean of easy and medium, as Table 5) and hard: at most the paper's mean + 2
    SEM; every seed trained and evaluated."""
    assert sorted(records) == ["easy", "hard", "medium"]
    assert all(r["n_seeds"] == 5 and len(r["rmse_per_seed"]) == 5 for r in records.values())
    nominal = (records["easy"]["rmse"] + records["medium"]["rmse"]) / 2
    paper_nominal, paper_sem = TABLE5_NOMINAL[(algo, "base")]
    hard, (paper_hard, paper_hard_sem, _) = records["hard"]["rmse"], NO_WIND[(algo, "base")]["hard"]
    assert np.isfinite([nominal, hard]).all()
    assert nominal <= paper_nominal + 2 * paper_sem, (nominal, paper_nominal, paper_sem)
    assert hard <= paper_hard + 2 * paper_hard_sem, (hard, paper_hard, paper_hard_sem)


def test_ppo_paper_preset_flies_the_papers_ppo_quality(tmp_path):
    """The paper's PPO settings, 750k steps per seed."""
    assert_within_the_papers_bars("ppo", sweep_records(tmp_path, "ppo", "paper"))


def test_sac_fast_preset_flies_the_papers_sac_quality(tmp_path):
    """SAC `fast` (ours: docs/sac.md), the paper's 750k steps per seed."""
    assert_within_the_papers_bars("sac", sweep_records(tmp_path, "sac", "fast"))
