"""The sweep command: clear errors, the PID sweep, PPO trained and recorded, and a sweep
killed with SIGKILL and run again ending with the uninterrupted sweep's numbers."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from experiments.__main__ import main
from experiments.paper_values import NO_WIND
from x8jax.agents import checkpoint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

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


def test_cpu_devices_are_checked_and_cannot_change_once_jax_has_started(capsys):
    jax.numpy.zeros(1).block_until_ready()  # this process's JAX has started
    have = len(jax.devices("cpu"))
    assert main(["run", "pid", "--cpu-devices", "0", "--dry-run"]) == 2
    assert "cpu devices must be a positive integer, got 0" in capsys.readouterr().err
    assert main(["run", "pid", "--cpu-devices", str(have), "--dry-run"]) == 0
    capsys.readouterr()
    assert main(["run", "pid", "--cpu-devices", str(have + 1), "--dry-run"]) == 2
    assert f"asked for {have + 1}, but the CPU has {have}" in capsys.readouterr().err


def test_dry_run_lists_the_pid_evaluations(capsys):
    assert main(["run", "pid", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "nominal/off/hard" in out and "gusts/severe/medium" in out
    assert out.count("/") >= 19 * 2


def test_run_pid_on_the_no_wind_sets_writes_summary_and_rerun_skips(tmp_path, capsys):
    out_dir = tmp_path / "pid"
    args = ["run", "nominal", "--algos", "pid", "--out", str(out_dir)]
    assert main(args) == 0
    records = json.loads((out_dir / "summary.json").read_text())
    assert [(r["scenario"], r["level"], r["refs"]) for r in records] == [
        ("nominal", "off", refs) for refs in ("easy", "medium", "hard")]
    assert all(RECORD_KEYS <= set(r) for r in records)
    easy = records[0]
    paper = NO_WIND[("pid", "base")]["easy"][0]
    assert easy["paper_rmse"] == paper and easy["rmse"] == pytest.approx(paper, rel=0.1)
    assert f"{paper:.4f}" in (out_dir / "summary.md").read_text()
    assert "Tables 5 and 6" in (out_dir / "summary.md").read_text()
    csv_lines = (out_dir / "summary.csv").read_text().splitlines()
    assert len(csv_lines) == 4 and csv_lines[0].startswith("controller,variant")
    png = out_dir / "figures" / "pid_base_nominal-trained_nominal_off_hard_0.png"
    assert png.stat().st_size > 10_000
    capsys.readouterr()
    assert main(args) == 0
    assert "skipped" in capsys.readouterr().out
    assert json.loads((out_dir / "summary.json").read_text()) == records
    assert main([*args, "--dry-run"]) == 0  # names the config id that the records carry
    assert f"pid/base trained on nominal [config {easy['config_id']}]:" in capsys.readouterr().out


def test_records_of_an_older_config_are_named_kept_or_replaced_and_trajectories_follow(
        tmp_path, capsys):
    out_dir = tmp_path / "pid"
    args = ["run", "nominal", "--algos", "pid", "--out", str(out_dir)]
    assert main(args) == 0
    today = json.loads((out_dir / "summary.json").read_text())
    config_id = today[0]["config_id"]
    old = [{**r, "config_id": "0123456789ab", "rmse": 1.0} for r in today]
    (out_dir / "summary.json").write_text(json.dumps(old))  # as a preset change leaves them
    old_run = out_dir / "runs" / "pid-base-nominal-quick-1seeds-0123456789ab"
    old_run.mkdir(parents=True)
    trajectory = out_dir / "trajectories" / "pid_base_nominal-trained_nominal_off_hard_0.npz"
    trajectory.unlink()  # a missing trajectory is flown again, even where no record is due
    capsys.readouterr()
    assert main([*args, "--dry-run"]) == 0
    assert "3 stale record(s) of config 0123456789ab in --out" in capsys.readouterr().out
    assert main(args) == 0  # kept beside today's records
    assert "3 stale record(s) of config 0123456789ab kept beside" in capsys.readouterr().out
    assert len(json.loads((out_dir / "summary.json").read_text())) == 6
    with np.load(trajectory) as data:
        assert str(data["config_id"]) == config_id
    assert main([*args, "--replace-stale"]) == 0
    out = capsys.readouterr().out
    assert "removed 3 stale record(s) of config 0123456789ab" in out and "skipped" in out
    assert json.loads((out_dir / "summary.json").read_text()) == today
    assert not old_run.exists()
    assert "0123456789ab" not in (out_dir / "report.md").read_text()


def test_a_done_run_without_its_saved_policy_is_not_trained_for_its_trajectories(
        tmp_path, monkeypatch, capsys):
    from experiments import runner, sweeps
    from experiments.controllers import run_setup
    run = sweeps.expand("nominal", ["ppo"], ["base"])[0]
    controller, n_seeds, setup = run_setup(run, "tiny")
    records = [{"controller": "ppo", "variant": "base", "train_scenario": "nominal",
                "preset": "tiny", "config_id": setup.fingerprint(), "n_seeds_requested": n_seeds,
                **vars(e), "n_key_sets": 1, "n_seeds": n_seeds, "rmse": 0.05, "rmse_sem": None,
                "roll_rmse": 0.05, "pitch_rmse": 0.05, "fluct": 0.01, "fluct_sem": None,
                "n_out_of_bounds": 0} for e in run.evaluations]  # runs/ was not copied with them
    (tmp_path / "summary.json").write_text(json.dumps(records))
    monkeypatch.setattr(runner, "obtain", lambda *args, **kwargs: pytest.fail("trained"))
    runner.run_sweep("nominal", str(tmp_path), "tiny", algos=["ppo"], variants=["base"])
    assert "all 3 done, skipped" in capsys.readouterr().out


@pytest.mark.slow  # 19 evaluations of the whole protocol; the no-wind test above is the fast one
def test_run_pid_evaluates_every_wind_setting_and_draws_the_bars(tmp_path):
    out_dir = tmp_path / "pid"
    assert main(["run", "pid", "--out", str(out_dir)]) == 0
    records = json.loads((out_dir / "summary.json").read_text())
    assert len(records) == 19
    assert all(RECORD_KEYS <= set(r) for r in records)
    assert {(r["scenario"], r["level"], r["refs"]) for r in records} >= {
        ("nominal", "off", "hard"), ("turbulence", "severe", "medium"), ("gusts", "light", "easy")}
    assert len((out_dir / "summary.csv").read_text().splitlines()) == 20
    pngs = {p.name for p in (out_dir / "figures").glob("*.png")}
    assert {"turbulence_bars.png", "gusts_bars.png"} <= pngs
    assert all((out_dir / "figures" / p).stat().st_size > 10_000 for p in pngs)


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


def sweep_command(out):
    """The PID and PPO `tiny` on the no-wind sets, 2 seeds: a whole sweep in one to two
    minutes."""
    return [sys.executable, "-m", "experiments", "run", "nominal", "--algos", "pid,ppo",
            "--preset", "tiny", "--seeds", "2", "--out", str(out)]


@pytest.fixture(scope="module")
def whole_sweep(tmp_path_factory):
    """One uninterrupted sweep in its own process, and the environment it ran with (with the
    tests' compilation cache, `conftest.py`, which the kill-and-rerun test's processes reuse)."""
    root = tmp_path_factory.mktemp("sweep")
    env = {**os.environ, "PYTHONPATH": ROOT}
    out = root / "whole"
    subprocess.run(sweep_command(out), cwd=ROOT, env=env, check=True, capture_output=True)
    return out, env


@pytest.mark.slow  # end to end: a whole sweep in a subprocess
def test_experiments_command_trains_and_records_ppo(whole_sweep):
    out, _ = whole_sweep
    records = json.loads((out / "summary.json").read_text())
    assert {(r["controller"], r["variant"], r["refs"]) for r in records} == {
        (c, "base", refs) for c in ("pid", "ppo") for refs in ("easy", "medium", "hard")}
    record = next(r for r in records if r["controller"] == "ppo")
    assert record["n_seeds"] == 2 and record["train_env_steps"] == 2048
    assert record["train_seeds"] == [1, 2164]
    assert record["paper_rmse"] == NO_WIND[("ppo", "base")]["easy"][0]
    assert record["policy_path"].startswith(str(out / "runs" / "ppo-base-nominal-tiny-2seeds-"))
    saved = checkpoint.load_policy(record["policy_path"])
    assert jax.tree.leaves(saved.params)[0].shape[0] == 2
    assert "ppo" in (out / "summary.md").read_text()
    report = (out / "report.md").read_text()
    assert "preset `tiny`" in report and "| ppo | base | nominal | 2 | 2,048 |" in report
    curve = out / "figures" / "learning_eval_rmse_nominal.png"
    assert f"]({curve.relative_to(out)})" in report and curve.stat().st_size > 10_000


def numbers(out):
    """Every record's key and measured values (times and paths left out)."""
    records = json.loads((out / "summary.json").read_text())
    keep = ("rmse", "fluct", "roll_rmse", "pitch_rmse", "rmse_per_seed", "n_out_of_bounds")
    return {(r["controller"], r["variant"], r["config_id"], r["refs"]):
            {k: r[k] for k in keep if k in r} for r in records}


@pytest.mark.slow  # end to end: a sweep killed and rerun
def test_sigkill_mid_sweep_then_rerun_gives_the_uninterrupted_numbers(whole_sweep, tmp_path):
    """A sweep killed (SIGKILL) between an agent's evaluations and run again skips what is
    done, flies the rest from the saved policy and ends with the uninterrupted sweep's records."""
    whole, env = whole_sweep
    broken = tmp_path / "broken"
    proc = subprocess.Popen(sweep_command(broken), cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    summary = broken / "summary.json"
    while not (summary.exists() and len(json.loads(summary.read_text() or "[]")) >= 4):
        assert proc.poll() is None and time.time() < deadline, "sweep ended before the kill"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    partial = numbers(broken)
    assert 4 <= len(partial) < 6  # killed inside PPO's evaluations: PID done, PPO in part

    rerun = subprocess.run(sweep_command(broken), cwd=ROOT, env=env, check=True,
                           capture_output=True, text=True)
    assert "pid/base: all 3 done, skipped" in rerun.stdout
    assert numbers(broken) == numbers(whole)
    assert all(numbers(broken)[k] == v for k, v in partial.items())
