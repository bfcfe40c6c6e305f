"""Runs that share a folder, stop on a signal or ask for too much (issue 45): the ``--out``
lock, SIGTERM/SIGINT in the host loop with the resume command, the merge of summary.json by
record key, range checks on every config field and the memory estimate checked before
compiling."""

import dataclasses
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import runner, safety
from experiments.__main__ import main
from x8jax.agents import interrupt, ppo, ranges, registry
from x8jax.agents.config import PresetConfig
from x8jax.agents.trainer import Trainer
from x8jax.task.policies import Policy, no_state

ROOT = Path(__file__).resolve().parents[1]


def test_a_second_run_into_a_locked_folder_stops_at_once_naming_the_holder(tmp_path, capsys):
    """The holder is another process; its lock goes when it dies, however it dies."""
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from experiments.safety import folder_lock\n"
         "with folder_lock(sys.argv[1], 'the holder --its-options'):\n"
         "    print('locked', flush=True); time.sleep(120)", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "locked\n"
        start = time.time()
        assert main(["run", "pid", "--out", str(out)]) == 2
        assert time.time() - start < 10
        err = capsys.readouterr().err
        assert f"is in use by another run (pid {holder.pid}: the holder --its-options)" in err
        assert not (out / "summary.json").exists()
    finally:
        holder.kill()
        holder.wait()
    with safety.folder_lock(str(out), "after the holder died"):  # released by its death
        assert json.loads((out / safety.LOCK_NAME).read_text())["pid"] == os.getpid()


# The cheapest training there is for the signal test: a registered algorithm whose iterations
# only wait (a host callback), so the test's time goes to the signal, not to compiling PPO.
@dataclasses.dataclass(frozen=True)
class WaitConfig(PresetConfig):
    num_iterations: int = 20
    PRESETS = {"tiny": {}}


def wait_trainer(config: WaitConfig, env_params) -> Trainer:
    del env_params

    def update(state, index):
        waited = jax.pure_callback(lambda x: (time.sleep(0.1), x)[1],
                                   jax.ShapeDtypeStruct((), jnp.float32), index * 1.0,
                                   vmap_method="sequential")
        key, k_step = jax.random.split(state["key"])
        action = jnp.clip(state["action"] + 0.1 * jax.random.normal(k_step, (2,)), -1, 1)
        return ({"action": action, "key": key},
                {"episode_return": -jnp.abs(action).sum() + 0.0 * waited})

    return Trainer(init=lambda key, hyper: ({"action": jnp.zeros(2), "key": key}, {}),
                   update=update, policy_params=lambda s: {"action": s["action"]},
                   policy=WAIT_POLICY, num_iterations=config.num_iterations,
                   env_steps_per_iteration=1, env_steps_init=0, default_hyper=())


WAIT_POLICY = Policy(init=no_state, act=lambda params, state, obs, key: (params["action"], state))


def register_wait():
    """The waiting algorithm in the registry (the subprocesses below call this)."""
    registry.register(registry.Algorithm(name="wait", config_type=WaitConfig,
                                         make_trainer=wait_trainer,
                                         policy=lambda config: WAIT_POLICY))


def wait_sweep(out) -> tuple:
    """The command line of a sweep training the waiting algorithm, and its environment (with
    the tests' compilation cache, `conftest.py`, shared by the test's processes)."""
    code = ("import sys; sys.path.insert(0, sys.argv.pop(1)); import test_run_safety; "
            "test_run_safety.register_wait(); from experiments.__main__ import main; "
            "sys.exit(main())")
    env = dict(os.environ)
    return ([sys.executable, "-c", code, str(ROOT / "tests"), "run", "nominal", "--algos",
             "wait", "--preset", "tiny", "--cpu-devices", "1", "--out", str(out)], env)


def measured(out) -> dict:
    """Every record without what differs between runs of the same sweep (times, paths and
    where the training resumed from)."""
    volatile = {"train_seconds", "train_env_steps_per_s", "policy_path",
                "train_resumed_from_iteration"}
    return {runner.record_key(r): {k: v for k, v in r.items() if k not in volatile}
            for r in json.loads((out / "summary.json").read_text())}


@pytest.fixture
def wait_algorithm():
    """The waiting algorithm, registered for one test only."""
    register_wait()
    yield
    registry.REGISTRY.pop("wait")


def test_sigterm_mid_training_stops_after_the_chunk_and_the_same_command_resumes(
        tmp_path, capsys, wait_algorithm):
    """In this process (its programs compile once): a SIGTERM while a sweep trains makes
    `main` return 143 after a saved chunk, naming what it kept and the command; that command
    resumes there and ends with the uninterrupted sweep's records. The test below runs the
    same in subprocesses, for the process's real exit status."""
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    sweep = lambda out: ["run", "nominal", "--algos", "wait", "--preset", "tiny", "--out",
                         str(out)]
    assert main(sweep(whole)) == 0

    def terminate_once_a_chunk_is_saved():
        deadline = time.time() + 60
        while not list(stopped.glob("runs/*/training.npz")) and time.time() < deadline:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGTERM)

    capsys.readouterr()
    threading.Thread(target=terminate_once_a_chunk_is_saved, daemon=True).start()
    assert main(sweep(stopped)) == 143
    err = capsys.readouterr().err
    kept = re.search(r"wait/base: training progress at iteration (\d+)/20 in (\S+)", err)
    assert kept and int(kept[1]) < 20 and Path(kept[2]).exists(), err
    assert not (stopped / "summary.json").exists()
    resume = shlex.split(err.rstrip().splitlines()[-1].strip())
    assert resume[resume.index("run"):] == sweep(stopped)
    assert main(resume[resume.index("run"):]) == 0
    assert f"resumed from {kept[2]} at iteration {kept[1]}/20" in capsys.readouterr().out
    assert measured(stopped) == measured(whole) and len(measured(whole)) == 3


@pytest.mark.slow  # three subprocesses; the in-process test above is the fast one
def test_sigterm_mid_training_keeps_the_progress_and_the_printed_command_resumes(tmp_path):
    """The uninterrupted sweep runs beside the one stopped; the rerun reuses their compiled
    programs (the persistent cache: a rerun in 16 s instead of 22 s, measured)."""
    whole, stopped = tmp_path / "whole", tmp_path / "stopped"
    command, env = wait_sweep(whole)
    uninterrupted = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
    command, env = wait_sweep(stopped)
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not list(stopped.glob("runs/*/training.npz")):  # a chunk is saved: mid-training
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.02)
    sent = time.time()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 143 and time.time() - sent < 30, err
    kept = re.search(r"wait/base: training progress at iteration (\d+)/20 in (\S+)", err)
    assert kept and int(kept[1]) < 20 and Path(kept[2]).exists(), err
    assert "0 record(s) in" in err and not (stopped / "summary.json").exists()
    resume = err.rstrip().splitlines()[-1].strip()
    assert shlex.split(resume) == command
    assert uninterrupted.wait(timeout=120) == 0, uninterrupted.stderr.read()

    rerun = subprocess.run(shlex.split(resume), cwd=ROOT, env=env, check=True,
                           capture_output=True, text=True)
    assert f"resumed from {kept[2]} at iteration {kept[1]}/20" in rerun.stdout
    records = json.loads((stopped / "summary.json").read_text())
    assert {r["train_resumed_from_iteration"] for r in records} == {int(kept[1])}
    assert measured(stopped) == measured(whole) and len(records) == 3


def test_the_first_signal_asks_the_second_exits_and_handlers_come_back(monkeypatch):
    before = {s: signal.getsignal(s) for s in interrupt.SIGNALS}
    interrupt.check_stop("nothing asked: no stop")
    exits = []
    monkeypatch.setattr(interrupt.os, "_exit", exits.append)
    with interrupt.stop_on_signals():
        os.kill(os.getpid(), signal.SIGINT)
        with pytest.raises(interrupt.Interrupted) as stop:
            interrupt.check_stop("what was kept")
        assert stop.value.exit_status == 130 and stop.value.kept == ["what was kept"]
        os.kill(os.getpid(), signal.SIGTERM)  # a second signal exits at once
        assert exits == [143]
    assert {s: signal.getsignal(s) for s in interrupt.SIGNALS} == before
    interrupt.check_stop("outside again: no stop")


def test_summary_json_merges_by_record_key_so_two_writers_both_survive(tmp_path):
    def record(controller, rmse):
        return {"controller": controller, "variant": "base", "train_scenario": "nominal",
                "preset": "tiny", "config_id": controller, "scenario": "nominal", "level": "off",
                "refs": "easy", "n_seeds_requested": 1, "n_key_sets": 1, "n_seeds": 1,
                "rmse": rmse, "fluct": 0.0, "roll_rmse": rmse, "pitch_rmse": rmse,
                "n_out_of_bounds": 0}

    first, second = [record("ppo", 0.1)], [record("sac", 0.2)]  # both read an empty file
    runner.save_sweep_records(str(tmp_path), first)
    merged = runner.save_sweep_records(str(tmp_path), second)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == merged == [record("ppo", 0.1), record("sac", 0.2)]
    runner.save_sweep_records(str(tmp_path), [record("ppo", 0.3)])  # one's own row: replaced
    assert json.loads((tmp_path / "summary.json").read_text()) == [record("sac", 0.2),
                                                                   record("ppo", 0.3)]


@pytest.mark.parametrize("setting,message", [
    ("ppo.learning_rate=-1", "ppo.learning_rate=-1.0 is out of range: must be > 0"),
    ("sac.batch_size=0", "SACConfig.batch_size must be a positive integer, got 0"),
    ("ppo.num_envs=-2", "PPOConfig.num_envs must be a positive integer, got -2"),
    ("sac.gamma=1.5", "sac.gamma=1.5 is out of range: must be in [0, 1]"),
    ("tdmpc2.tau=0", "tdmpc2.tau=0.0 is out of range: must be in (0, 1]"),
    ("ppo.hidden=(64, 0)", "ppo.hidden=(64, 0) is out of range: must be an integer >= 1"),
])
def test_out_of_range_settings_are_refused_naming_field_value_and_range(capsys, setting,
                                                                       message):
    assert main(["run", "nominal", "--algos", "ppo,sac,tdmpc2", "--dry-run", "--set",
                 setting]) == 2
    assert message in capsys.readouterr().err


def test_every_numeric_field_of_every_preset_has_a_range_and_is_in_it():
    for name in registry.names():
        algorithm = registry.get(name)
        if not algorithm.trained:  # a designed controller's config has no presets
            continue
        for preset in algorithm.config_type.PRESETS:
            config = algorithm.config(preset)  # checked on the way
            unruled = [f for f in ranges.numeric_fields(config) if ranges.rule_for(name, f)
                       is None]
            assert not unruled, f"{name}: no range rule for {unruled}"
    with pytest.raises(ValueError, match=r"ppo\.learning_rate=-0\.5 is out of range"):
        ppo.PPOConfig.preset("tiny", learning_rate=-0.5)  # the library refuses it too
    with pytest.raises(ValueError, match=r"ppo.gamma=2.0 is out of range"):  # one model's
        ppo.PPOConfig.preset("tiny", gamma=np.array([0.9, 2.0]))


def test_an_oversized_run_is_refused_before_compiling_naming_both_numbers(tmp_path, capsys,
                                                                          monkeypatch):
    trained = []
    monkeypatch.setattr(runner, "run_sweep", lambda *args, **kwargs: trained.append(args))
    args = ["run", "nominal", "--algos", "ppo", "--preset", "tiny", "--seeds", "200000",
            "--out", str(tmp_path)]
    start = time.time()
    assert main(args) == 2
    assert time.time() - start < 20 and not trained
    err = capsys.readouterr().err
    need, have = re.search(r"needs about ([\d.]+) GiB for 200000 model\(s\).* more than the "
                           r"([\d.]+) [GMK]iB available", err).groups()
    assert float(need) > 20  # PPO tiny holds about 0.4 MiB per model
    assert "--devices" in err and "--block-size" in err and "--skip-memory-check" in err
    assert main(args + ["--skip-memory-check"]) == 0 and len(trained) == 1


def test_the_dry_run_shows_every_runs_memory_and_sac_fast_fits_a_24_gib_machine(capsys):
    """SAC's is the largest of the fast presets, by its replay buffers (measured: PPO's about
    12 MiB for 5 seeds, TD-MPC2's about 0.2 GiB for 2)."""
    assert main(["run", "nominal", "--algos", "pid,sac", "--variants", "base,caps",
                 "--preset", "fast", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "memory" not in lines[0] and lines[0].startswith("pid/base")
    units = {"KiB": 2 ** 10, "MiB": 2 ** 20, "GiB": 2 ** 30}
    memory = {}
    for line in lines[1:]:
        value, unit, models = re.search(r"memory ~([\d.]+) (\wiB) for (\d+) model", line).groups()
        memory[line.split()[0]] = (float(value) * units[unit], int(models))
        assert "per model (parameters" in line and "replay" in line and "batch" in line
    assert set(memory) == {"sac/base", "sac/caps"} and memory["sac/base"][1] == 5
    assert 5 * 100 * 2 ** 20 < memory["sac/base"][0] < 24 * 2 ** 30  # 5 buffers of 750k steps


def test_a_float_field_named_like_a_count_need_only_be_positive():
    """An outside algorithm's ``step_size: float = 0.5`` matches the ``*_size`` count rule by
    name; its declared float keeps it a positive number, not an integer >= 1."""
    @dataclasses.dataclass(frozen=True)
    class StepConfig:
        step_size: float = 0.5
        batch_size: int = 8

    ranges.check_ranges(StepConfig())
    with pytest.raises(ValueError, match=r"step\.step_size=0\.0 is out of range: must be > 0"):
        ranges.check_ranges(StepConfig(step_size=0.0))
    with pytest.raises(ValueError, match=r"step\.batch_size=0\.5 .*an integer >= 1"):
        ranges.check_ranges(StepConfig(batch_size=0.5))
