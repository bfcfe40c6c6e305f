"""``python -m experiments fly``: a paper checkpoint or a saved policy flown on one setting;
``--version``; an unwritable ``--out`` refused before any work."""

import csv
import json
from pathlib import Path

import pytest

from experiments.__main__ import main
from x8jax.agents import checkpoint, ppo
from x8jax.interop.paper_checkpoints import load_paper_checkpoint

PT = Path(__file__).resolve().parents[2] / "shared/paper-models/ppo/base/seed_1.pt"


@pytest.mark.skipif(not PT.is_file(), reason=f"no checkpoint at {PT}")
@pytest.mark.slow  # the paper's agents
def test_fly_a_paper_checkpoint_and_the_same_policy_saved(tmp_path, capsys):
    argv = ["fly", "--policy", str(PT), "--target", "20", "-10", "--scenario", "gusts",
            "--level", "moderate", "--out", str(tmp_path / "pt")]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "the paper's ppo checkpoint" in printed and "gusts/moderate" in printed
    metrics = json.loads((tmp_path / "pt" / "metrics.json").read_text())
    assert metrics["target_deg"] == [20.0, -10.0] and metrics["n_seeds"] == 1
    assert 0.0 < metrics["rmse"] < 0.2  # the paper's PPO tracks the target
    with open(tmp_path / "pt" / "trajectory.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2000 and float(rows[-1]["phi_ref"]) == pytest.approx(0.349066, 1e-5)
    assert abs(float(rows[-1]["phi"]) - 0.349066) < 0.05  # it got there
    assert (tmp_path / "pt" / "trajectory.png").stat().st_size > 10_000

    policy, params, _ = load_paper_checkpoint(PT)
    saved = checkpoint.save_policy(str(tmp_path / "saved"), "ppo", ppo.PPOConfig.preset("tiny"),
                                   params)
    assert main(["fly", "--policy", saved, "--target", "20", "-10", "--scenario", "gusts",
                 "--level", "moderate", "--out", str(tmp_path / "dir")]) == 0
    again = json.loads((tmp_path / "dir" / "metrics.json").read_text())
    assert again["rmse"] == metrics["rmse"]  # the same policy, whichever way it was stored


def test_bad_fly_options_and_version_are_clear(tmp_path, capsys):
    assert main(["fly", "--policy", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "neither a saved policy directory" in capsys.readouterr().err
    assert main(["run", "pid", "--out", "/proc/x8jax-no"]) == 2
    assert "--out /proc/x8jax-no: cannot write there" in capsys.readouterr().err
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("x8jax ")


def test_fly_a_saved_tdmpc2_model_with_another_evaluation_setting(tmp_path, capsys):
    """``--set eval_action=prior`` flies the saved model's policy prior alone: the metrics of
    `tdmpc2.prior_policy` on the same parameters; an unknown field names the fields there are."""
    import jax
    import jax.numpy as jnp
    from x8jax import make_params
    from x8jax.agents import tdmpc2
    from x8jax.task.evaluate import make_evaluate, seed_statistics
    from x8jax.task.env import ACTION_SIZE, OBS_SIZE
    config = tdmpc2.TDMPC2Config.preset("tiny")
    params = jax.tree.map(lambda x: x[None], tdmpc2.init_params(
        config, jax.random.PRNGKey(0), OBS_SIZE, ACTION_SIZE))
    saved = checkpoint.save_policy(str(tmp_path / "saved"), "tdmpc2", config, params)
    assert main(["fly", "--policy", saved, "--target", "20", "-10", "--set", "eval_action=prior",
                 "--out", str(tmp_path / "prior")]) == 0
    assert "with eval_action=prior" in capsys.readouterr().out
    flown = json.loads((tmp_path / "prior" / "metrics.json").read_text())
    target = jnp.deg2rad(jnp.array([[20.0, -10.0]]))
    direct = seed_statistics(jax.device_get(make_evaluate(tdmpc2.prior_policy(config))(
        params, make_params("nominal"), target, jax.random.PRNGKey(0))))
    assert flown["settings"] == ["eval_action=prior"]
    assert flown["rmse"] == pytest.approx(direct["rmse"], rel=1e-6)
    assert main(["fly", "--policy", saved, "--set", "eval_std=0.1",
                 "--out", str(tmp_path / "bad")]) == 2
    error = capsys.readouterr().err
    assert "--set 'eval_std=0.1'" in error and "eval_max_std" in error
