"""``python -m experiments paper-agents`` on a small part of the protocol: files, records,
resume."""

import json
from pathlib import Path

import pytest

from experiments.__main__ import main
from experiments.paper_values import NO_WIND, TURBULENCE

PPO_EASY = NO_WIND[("ppo", "base")]["easy"][0]  # Table 5
PPO_LIGHT, PID_LIGHT = (TURBULENCE[c]["easy"][1] for c in ("ppo", "pid"))  # Figure 4, light

# Slow tier: the paper's agents through the command line
pytestmark = pytest.mark.slow

MODELS = Path(__file__).resolve().parents[2] / "shared" / "paper-models"


def test_bad_options_are_clear_errors(tmp_path, capsys):
    assert main(["paper-agents", "--models", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "nowhere" in err and "ALGO/VARIANT/seed_N.pt" in err and "FW-FlightControl" in err
    if MODELS.is_dir():
        assert main(["paper-agents", "--models", str(MODELS), "--variants", "huge"]) == 2
        assert "unknown variant 'huge'" in capsys.readouterr().err
        assert main(["paper-agents", "--models", str(MODELS), "--refs", "extreme"]) == 2
        assert "easy, medium, hard" in capsys.readouterr().err
    assert main(["paper-agents", "--key-sets", "0"]) == 2
    assert "--key-sets must be at least 1, got 0" in capsys.readouterr().err


@pytest.mark.skipif(not MODELS.is_dir(), reason=f"no checkpoints at {MODELS}")
def test_one_variant_and_the_pid_fly_and_a_rerun_skips(tmp_path, capsys):
    out = tmp_path / "agents"
    argv = ["paper-agents", "--models", str(MODELS), "--out", str(out), "--algos", "ppo",
            "--variants", "base,turbulence", "--refs", "easy", "--levels", "light",
            "--key-sets", "2"]
    assert main(argv) == 0
    assert "[8/8] pid/base turbulence light easy replay" in capsys.readouterr().out
    records = json.loads((out / "summary.json").read_text())
    settings = {(r["controller"], r["variant"], r["scenario"], r["level"], r["refs"]): r
                for r in records}
    assert set(settings) == {("ppo", "base", "nominal", "off", "easy"),
                             ("ppo", "turbulence", "turbulence", "light", "easy"),
                             ("pid", "base", "nominal", "off", "easy"),
                             ("pid", "base", "turbulence", "light", "easy")}
    base = settings[("ppo", "base", "nominal", "off", "easy")]
    assert base["source"] == "paper-checkpoint" and base["seeds"] == [1, 2164, 2989, 4508, 6930]
    assert base["paper_rmse"] == PPO_EASY and abs(base["rmse_rel_error"]) < 0.02
    assert base["n_key_sets"] == 1 and base["rmse_spread"] is None
    wind = settings[("ppo", "turbulence", "turbulence", "light", "easy")]
    assert wind["paper_variant"] == "caps" and wind["paper_rmse"] == PPO_LIGHT
    assert wind["n_key_sets"] == 2 and len(wind["rmse_per_key"]) == 2
    assert wind["rmse"] == pytest.approx(sum(wind["rmse_per_key"]) / 2)
    assert wind["rmse_spread"] > 0 and wind["n_seeds"] == 5
    # The paper's own randomness replayed: its Figure 4 value within 3 % (random keys: ~2 %
    # apart from each other at this level, up to 17 % from the paper at severe).
    assert abs(wind["replay_rel_error"]) < 0.03 and wind["replay_rmse"] != wind["rmse"]
    assert base["replay_rmse"] is None  # no wind: nothing random to replay
    pid = settings[("pid", "base", "turbulence", "light", "easy")]
    assert pid["source"] == "x8jax" and pid["paper_rmse"] == PID_LIGHT
    assert len(json.loads((out / "evaluations.json").read_text())) == 8
    report = (out / "report.md").read_text()
    assert "Signed error against the paper" in report
    assert "| ppo | turbulence | turbulence |" in report
    assert f"{PPO_LIGHT:.4f}" in report and "turbulence_bars.png" in report
    assert (out / "summary.csv").read_text().splitlines()[0].endswith("replay_rel_error")
    assert f"{PPO_EASY:.4f}" in (out / "summary.md").read_text()
    assert (out / "figures" / "turbulence_bars.png").stat().st_size > 10_000

    assert main(argv) == 0
    rerun = capsys.readouterr().out
    assert "ppo/base: all done, skipped" in rerun and "pid/base: all done, skipped" in rerun
    assert "key set" not in rerun
    assert json.loads((out / "summary.json").read_text()) == records
