import json

import pytest

from experiments.__main__ import main

RECORD_KEYS = {"controller", "variant", "scenario", "level", "refs", "n_seeds", "rmse",
               "rmse_sem", "roll_rmse", "pitch_rmse", "fluct", "fluct_sem", "n_out_of_bounds"}


def test_unknown_sweep_preset_and_algo_are_clear_errors(capsys):
    assert main(["run", "everything"]) == 2
    assert "unknown sweep 'everything'" in capsys.readouterr().err
    assert main(["run", "pid", "--preset", "huge"]) == 2
    assert "quick" in capsys.readouterr().err
    assert main(["run", "nominal", "--algos", "dqn"]) == 2
    assert "pid" in capsys.readouterr().err
    assert main(["run", "pid", "--seeds", "-1"]) == 2
    assert "-1" in capsys.readouterr().err


def test_dry_run_lists_the_pid_evaluations(capsys):
    assert main(["run", "pid", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "nominal/off/hard" in out and "gusts/severe/medium" in out
    assert out.count("/") >= 19 * 2


def test_run_pid_writes_summary_and_rerun_skips(tmp_path, capsys):
    out_dir = tmp_path / "pid"
    assert main(["run", "pid", "--out", str(out_dir)]) == 0
    records = json.loads((out_dir / "summary.json").read_text())
    assert len(records) == 19
    assert all(RECORD_KEYS <= set(r) for r in records)
    assert {(r["scenario"], r["level"], r["refs"]) for r in records} >= {
        ("nominal", "off", "hard"), ("turbulence", "severe", "medium"), ("gusts", "light", "easy")}
    easy = next(r for r in records if r["scenario"] == "nominal" and r["refs"] == "easy")
    assert easy["paper_rmse"] == 0.0229 and easy["rmse"] == pytest.approx(0.0229, rel=0.1)
    assert "0.0229" in (out_dir / "summary.md").read_text()
    assert "Tables 5 and 6" in (out_dir / "summary.md").read_text()
    csv_lines = (out_dir / "summary.csv").read_text().splitlines()
    assert len(csv_lines) == 20 and csv_lines[0].startswith("controller,variant")
    pngs = {p.name for p in (out_dir / "figures").glob("*.png")}
    assert {"turbulence_bars.png", "gusts_bars.png", "pid_base_nominal_off_hard_0.png"} <= pngs
    assert all((out_dir / "figures" / p).stat().st_size > 10_000 for p in pngs)
    capsys.readouterr()
    assert main(["run", "pid", "--out", str(out_dir)]) == 0
    assert "skipped" in capsys.readouterr().out
    assert json.loads((out_dir / "summary.json").read_text()) == records


def test_list_gives_runs_and_cost_estimates_per_preset(capsys):
    assert main(["list", "paper"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("estimates for this device (cpu")
    assert "paper: 15 run(s); total" in out and "ppo/caps trained on gusts_mix" in out
    ppo_paper = next(line for line in out.splitlines() if "ppo/base trained on nominal" in line)
    minutes = float(ppo_paper.split("paper ~")[1].split(" min")[0])
    assert 1 <= minutes <= 15  # 750k steps x 5 seeds at the measured rate, plus evaluation
    assert main(["list", "--preset", "huge"]) == 2
    assert "unknown preset 'huge'" in capsys.readouterr().err
