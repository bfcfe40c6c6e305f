"""The agent contract: an algorithm defined in one file outside the package
(examples/toy_agent.py) is found by ``--import`` and by an entry point, runs through the sweep
CLI, is saved and loaded as a policy, resumes an interrupted training with the same bits and
trains alike from the host loop and as one program; `register` checks what a sweep needs; the
built-in controllers, learned and designed, are found and described by the registry."""

import csv
import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.__main__ import main
from x8jax import make_params
from x8jax.agents import checkpoint, registry
from x8jax.agents.host_loop import run_training
from x8jax.agents.trainer import train_from

ROOT = Path(__file__).resolve().parents[1]
TOY_FILE = str(ROOT / "examples" / "toy_agent.py")
toy_agent = registry.import_plugin(TOY_FILE)  # the module --import runs, as `toy_agent`
registry.REGISTRY.pop(toy_agent.TOY.name)  # registered on import; the fixture registers it


@pytest.fixture
def toy():
    """The toy algorithm, registered for one test only."""
    registry.register(toy_agent.TOY)
    yield toy_agent.TOY
    registry.REGISTRY.pop(toy_agent.TOY.name)


def test_an_algorithm_from_a_file_runs_through_the_sweep_cli(toy, tmp_path, capsys):
    """``--import examples/toy_agent.py`` in a fresh process (nothing registered beforehand)
    makes ``--algos toy`` a sweep of its base and AVP variants; its rows are in summary.csv,
    its policy loads here, and the same sweep here skips what that process recorded."""
    out = tmp_path / "sweep"
    args = ["run", "nominal", "--algos", "toy", "--variants", "base,avp", "--preset", "tiny",
            "--import", TOY_FILE, "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    proc = subprocess.run([sys.executable, "-m", "experiments", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(out / "summary.csv") as f:
        rows = [row for row in csv.DictReader(f) if row["controller"] == "toy"]
    assert sorted((row["variant"], row["refs"]) for row in rows) == [
        (v, refs) for v in ("avp", "base") for refs in ("easy", "hard", "medium")]
    assert all(np.isfinite(float(row["rmse"])) for row in rows)
    records = json.loads((out / "summary.json").read_text())
    assert all(r["controller"] == "toy" and r["train_env_steps"] == 4 * 50 for r in records)
    clips = {r["variant"]: r["train_reward_clips"] for r in records}
    assert clips["avp"] == [0.25, 0.25, 0.5] and clips["base"] != clips["avp"]
    base = next(r for r in records if r["variant"] == "base")
    saved = checkpoint.load_policy(base["policy_path"])
    assert saved.policy is toy_agent.TOY_POLICY
    assert saved.config == toy_agent.ToyConfig.preset("tiny")
    assert saved.params["action"].shape == (1, 2)  # one seed
    curves = np.load(os.path.join(os.path.dirname(base["policy_path"]), "curves.npz"))
    assert {"steps", "episode_return", "mean_error"} <= set(curves.files)  # every metric kept
    assert curves["mean_error"].shape == (1, curves["steps"].size)
    assert main(args) == 0  # a rerun skips everything (the file is not run again)
    assert capsys.readouterr().out.count("all 3 done, skipped") == 2
    # Its runs copied into another folder are flown from there, and recorded where they lie.
    moved = tmp_path / "moved"
    shutil.copytree(out / "runs", moved / "runs")
    assert main(args[:-1] + [str(moved)]) == 0
    assert capsys.readouterr().out.count("trained policy loaded") == 2
    paths = {r["policy_path"] for r in json.loads((moved / "summary.json").read_text())}
    assert len(paths) == 2 and all(p.startswith(str(moved / "runs")) for p in paths)


def test_a_new_algorithm_resumes_with_the_same_bits(toy, tmp_path):
    trainer = toy.make_trainer(toy.config("tiny"), make_params("nominal"))
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    reference, _ = run_training(trainer, keys, progress=None, chunk=1)
    path = str(tmp_path / "training.npz")

    def interrupt(line):
        raise KeyboardInterrupt(line)

    with pytest.raises(KeyboardInterrupt):
        run_training(trainer, keys, progress=interrupt, print_every_s=0.0, chunk=1,
                     checkpoint=path)
    resumed, timing = run_training(trainer, keys, progress=None, chunk=2, checkpoint=path)
    assert timing["resumed_from"] == 1
    for a, b in zip(jax.tree.leaves(reference), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.allclose(np.asarray(resumed["policy_params"]["action"]), 0.0)  # it moved


@pytest.mark.slow  # trains a second time in one program
def test_the_host_loop_trains_what_the_single_program_trains(toy):
    """`run_training` (vmapped init, chunked loop) against ``jit(vmap(train_from(trainer)))``,
    the one program a notebook compiles, for two models and for one alone: equal up to the
    float rounding of separate compilations. (Each algorithm's own tests check that a model's
    bits do not depend on what is trained beside it in one program.)"""
    trainer = toy.make_trainer(toy.config("tiny"), make_params("nominal"))
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    single = jax.device_get(jax.jit(jax.vmap(train_from(trainer)))(keys))
    hosted, timing = run_training(trainer, keys, progress=None, chunk=3)
    alone, _ = run_training(trainer, keys[:1], progress=None, chunk=3)
    assert timing["env_steps_per_model"] == 4 * 50
    first_model = jax.tree.map(lambda x: x[:1], single)
    for got, want in ((hosted, single), (alone, first_model)):
        for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    actions = single["policy_params"]["action"]
    assert not np.allclose(actions, 0.0) and not np.allclose(actions[0], actions[1])


def test_registry_describes_the_built_in_controllers():
    assert registry.names()[:7] == ("pid", "lqr", "mppi-oracle", "ppo", "sac", "tdmpc2", "apg")
    assert registry.paper_names() == ("pid", "ppo", "sac", "tdmpc2")
    pid = registry.get("pid")
    assert not pid.trained and tuple(pid.variants) == ("base",) and pid.seeds(5) == (0,)
    assert registry.get("lqr").wind_variant == "base" and registry.get("ppo").trained
    ppo = registry.get("ppo")
    assert ppo.config("paper", "caps").hyper.caps_lambda == registry.CAPS_WEIGHT
    assert ppo.config("paper").hyper.caps_lambda == 0.0
    clips = ppo.train_params("avp", make_params("nominal")).reward_clips
    np.testing.assert_allclose(np.asarray(clips), (0.45, 0.45, 0.1))
    assert registry.get("sac").wind_variant == "caps"
    tdmpc2 = registry.get("tdmpc2")
    assert tdmpc2.wind_variant == "avp" and tdmpc2.paper_table_variants == ("base", "avp")
    base = make_params("nominal")
    assert registry.get("sac").train_params("base", base) is base


def test_tables_label_beyond_the_paper_what_the_registry_says_the_paper_did_not_fly(toy):
    from experiments.paper_values import beyond_the_paper, controller_label
    assert [beyond_the_paper(n) for n in registry.paper_names()] == [False] * 4
    assert all(beyond_the_paper(n) for n in ("lqr", "mppi-oracle", "apg", toy.name, "nobody"))
    assert controller_label(toy.name) == f"{toy.name} (beyond the paper)"
    assert controller_label("ppo") == "ppo"


def test_a_variant_setting_for_one_preset_applies_under_that_preset_only():
    variant = registry.Variant(settings={"caps_lambda": 0.05}, preset_settings={"fast": {
        "n_step": 5, "caps_lambda": 0.1}})
    assert variant.settings_for("fast") == {"n_step": 5, "caps_lambda": 0.1}
    assert variant.settings_for("paper") == {"caps_lambda": 0.05}
    sac = registry.get("sac")  # AVP learns with 5-step targets under fast, base with fast's 20
    assert (sac.config("fast", "avp").n_step, sac.config("fast", "base").n_step) == (5, 20)
    assert sac.config("paper", "avp").n_step == 1 and sac.config("fast", "avp", n_step=3).n_step == 3
    tdmpc2 = registry.get("tdmpc2")  # base: edge targets, 750k frames, a tighter planner
    base, avp = tdmpc2.config("fast", "base"), tdmpc2.config("fast", "avp")
    assert base.to_dict()["edge_targets"] == 0.25 and "edge_targets" not in avp.to_dict()
    assert (base.total_steps, avp.total_steps) == (750_000, 400_000)  # AVP's config id keeps
    assert (base.eval_max_std, avp.eval_max_std) == (0.05, 0.2)
    assert tdmpc2.config("paper", "base").total_steps == 750_000


def test_registry_errors_name_what_exists():
    with pytest.raises(ValueError, match="ppo"):
        registry.get("a2c")
    with pytest.raises(ValueError, match="caps"):
        registry.get("ppo").config("paper", "smooth")
    with pytest.raises(ValueError, match="wind_variant"):
        registry.register(dataclasses.replace(toy_agent.TOY, name="broken", wind_variant="caps"))


def test_register_checks_the_presets_a_sweep_needs():
    class NoTiny(toy_agent.ToyConfig):
        PRESETS = {"quick": {}}

    with pytest.raises(ValueError, match=r"broken: its config NoTiny has no preset 'tiny'.*"
                                         r"every algorithm needs the presets \['tiny'\]"):
        registry.register(dataclasses.replace(toy_agent.TOY, name="broken", config_type=NoTiny))
    smooth = registry.caps("caps_lambda")  # a setting the toy's config does not have
    with pytest.raises(ValueError, match="variant 'caps' on preset 'tiny'.*caps_lambda"):
        registry.register(dataclasses.replace(toy_agent.TOY, name="broken",
                                              variants={"base": registry.BASE, "caps": smooth}))
    with pytest.raises(ValueError, match="lacks preset, replace, to_dict, from_dict"):
        registry.register(dataclasses.replace(toy_agent.TOY, name="broken", config_type=dict))
    assert "broken" not in registry.REGISTRY


def test_an_installed_package_registers_through_its_entry_point(tmp_path, monkeypatch):
    """A distribution on the path naming ``toy_agent:TOY`` in the ``x8jax.agents`` group: the
    registry finds it when asked for a name it does not know."""
    info = tmp_path / "toy_agent-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-agent\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[x8jax.agents]\ntoy = toy_agent:TOY\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(registry, "_discovered", False)
    try:
        assert registry.get("toy") is toy_agent.TOY and "toy" in registry.names()
    finally:
        registry.REGISTRY.pop("toy", None)
