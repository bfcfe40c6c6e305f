"""Command-line conventions: ``--set`` overrides, the multi-device and multi-host options, the
console scripts; and the report's statistics (scipy's bootstrap, rliable's IQM and probability
of improvement)."""

import importlib
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from experiments.__main__ import main
from experiments.cli_args import parse_overrides
from experiments.reports import write_report
from experiments.stats import across_seeds_section, bootstrap_interval
from experiments.sweeps import expand

ROOT = Path(__file__).resolve().parents[1]


def test_set_overrides_one_field_and_shows_it_in_the_dry_run(capsys):
    assert main(["run", "nominal", "--algos", "ppo,sac", "--preset", "tiny", "--dry-run",
                 "--set", "ppo.learning_rate=1e-3", "--set", "gamma=0.95"]) == 0
    out = capsys.readouterr().out
    ppo_line = next(line for line in out.splitlines() if line.startswith("ppo/base"))
    sac_line = next(line for line in out.splitlines() if line.startswith("sac/base"))
    assert "learning_rate=0.001" in ppo_line and "gamma=0.95" in ppo_line
    assert "learning_rate" not in sac_line and "gamma=0.95" in sac_line
    runs = expand("smoothing", ["ppo"])
    overrides = parse_overrides(["num_envs=4", "ppo.hidden=(32, 32)", "caps_lambda=0"], runs,
                                "tiny")
    assert overrides == {"ppo": {"num_envs": 4, "hidden": (32, 32), "caps_lambda": 0.0}}
    assert type(overrides["ppo"]["caps_lambda"]) is float  # read as the field's type
    for text, value in (("true", True), ("True", True), ("false", False), ("FALSE", False)):
        assert parse_overrides([f"sac.obs_scaling={text}"], expand("nominal", ["sac"]),
                               "tiny") == {"sac": {"obs_scaling": value}}
    # A field that takes a name or a number (TD-MPC2's discount, "heuristic" by default).
    runs = expand("nominal", ["tdmpc2"])
    assert parse_overrides(["discount=0.97", "tdmpc2.eval_action=mean"], runs, "tiny") == {
        "tdmpc2": {"discount": 0.97, "eval_action": "mean"}}
    assert parse_overrides(["discount=table5"], runs, "tiny") == {
        "tdmpc2": {"discount": "table5"}}


@pytest.mark.parametrize("setting,message", [
    ("ppo.no_such_field=1", "unknown field 'no_such_field'; the fields are ppo: "),
    ("no_such_field=1", "sac: "),
    ("ppo.num_envs=two", "the field takes an int"),
    ("sac.obs_scaling=yes", "the field takes a bool (True or False) (preset value False)"),
    ("ppo.num_envs=0", "num_envs must be a positive integer"),
    ("tdmpc2.horizon=3", "'tdmpc2' is not trained in this run; trained: ['ppo', 'sac']"),
    ("learning_rate", "expected KEY=VALUE"),
])
def test_bad_set_is_an_error_naming_the_fields(capsys, setting, message):
    assert main(["run", "nominal", "--algos", "ppo,sac", "--dry-run", "--set", setting]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    if "unknown field" in message:
        assert "learning_rate" in err and "update_epochs" in err  # the fields are listed


def test_set_on_an_untrained_sweep_says_nothing_is_trained(capsys):
    assert main(["run", "pid", "--dry-run", "--set", "kp=1"]) == 2
    assert "nothing in this run is trained" in capsys.readouterr().err


def test_device_and_process_options_are_checked_before_any_work(capsys, tmp_path):
    out = str(tmp_path / "never")
    assert main(["run", "pid", "--devices", "0", "--out", out]) == 2
    assert "devices must be an integer from 1 to 1" in capsys.readouterr().err
    assert main(["run", "pid", "--num-processes", "2", "--out", out]) == 2
    assert "need --coordinator HOST:PORT" in capsys.readouterr().err
    assert main(["run", "pid", "--coordinator", "127.0.0.1:1", "--num-processes", "2",
                 "--process-id", "2", "--out", out]) == 2
    assert "--process-id must be from 0 to 1, got 2" in capsys.readouterr().err
    assert main(["run", "pid", "--block-size", "0", "--out", out]) == 2
    assert "block size must be a positive integer (models per block) or None, got 0" in (
        capsys.readouterr().err)
    assert not any((tmp_path / "never").iterdir())  # nothing was written


def test_list_names_the_devices_and_hosts(capsys):
    assert main(["list", "pid", "--preset", "tiny"]) == 0
    assert "devices: 1 cpu device(s) x 1 host process(es)" in capsys.readouterr().out


def test_console_scripts_point_at_the_module_entry_points(capsys):
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"x8jax-experiments": "experiments.__main__:main",
                       "x8jax-validation": "validation.__main__:main"}
    module, function = scripts["x8jax-experiments"].split(":")
    assert getattr(importlib.import_module(module), function) is main
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("x8jax ")
    # validation turns on float64 when imported: call its entry point in another process
    module, function = scripts["x8jax-validation"].split(":")
    shown = subprocess.run([sys.executable, "-c", f"import sys; from {module} import {function}; "
                            f"sys.exit({function}(['--help']))"], cwd=ROOT, capture_output=True,
                           text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert shown.returncode == 0 and "JSBSim" in shown.stdout, shown.stderr[-2000:]


def test_bootstrap_interval_is_scipys_percentile_interval():
    values = [0.031, 0.029, 0.040, 0.035, 0.027]
    low, high = bootstrap_interval(values, seed=3)
    expected = scipy.stats.bootstrap((np.array(values),), np.mean, method="percentile",
                                     rng=np.random.default_rng(3)).confidence_interval
    assert (low, high) == (expected.low, expected.high)
    assert min(values) < low < np.mean(values) < high < max(values)
    assert bootstrap_interval(values, seed=3) == (low, high)
    assert bootstrap_interval([0.03]) is None and bootstrap_interval([]) is None
    assert bootstrap_interval([0.02, 0.02]) == (0.02, 0.02)


def records_of(controller, rmse_per_seed_by_refs):
    return [{"controller": controller, "variant": "base", "train_scenario": "nominal",
             "config_id": controller, "scenario": "nominal", "level": "off", "refs": refs,
             "rmse": float(np.mean(per_seed)), "rmse_per_seed": per_seed,
             "n_seeds": len(per_seed), "roll_rmse": 0.0, "pitch_rmse": 0.0, "fluct": 0.0,
             "n_out_of_bounds": 0}
            for refs, per_seed in rmse_per_seed_by_refs.items()]


def test_report_gives_iqm_and_probability_of_improvement_across_seeds(tmp_path):
    pytest.importorskip("rliable")
    rng = np.random.default_rng(0)
    good = {refs: list(0.03 + 0.005 * rng.random(5)) for refs in ("easy", "medium")}
    bad = {refs: list(0.08 + 0.005 * rng.random(5)) for refs in ("easy", "medium")}
    records = records_of("ppo", good) + records_of("sac", bad)
    section = across_seeds_section(records)
    iqm = scipy.stats.trim_mean(np.concatenate([good["easy"], good["medium"]]), 0.25)
    assert "#### No wind" in section
    assert f"| 1 | ppo/base (nominal) | 2 | 5 | {iqm:.3f} | [" in section  # no PID: raw RMSE
    assert "| 1 | - | 1.00 |" in section and "| 2 | 0.00 | - |" in section  # P(row better)
    assert across_seeds_section(records) == section  # a fixed bootstrap seed
    # a run's interval is the same whatever runs stand beside it
    spread = {refs: list(0.05 + 0.1 * rng.random(5)) for refs in ("easy", "medium")}
    alone = across_seeds_section(records_of("tdmpc2", spread))
    beside = across_seeds_section(records + records_of("tdmpc2", spread))
    row = next(line for line in alone.splitlines() if "| tdmpc2/base" in line)
    assert row[5:] in beside
    write_report(records, str(tmp_path / "report.md"), "nominal", "tiny", [])
    report = (tmp_path / "report.md").read_text()
    assert "### Across seeds (rliable)" in report
    assert "training split over up to 1 cpu device(s) x 1 host process(es)" in report


def test_across_seeds_normalises_by_the_pid_and_answers_for_the_model_based_run():
    pytest.importorskip("rliable")
    pid = {"easy": [0.02], "medium": [0.06]}
    tdmpc2 = {"easy": [0.010, 0.011, 0.012, 0.010, 0.011], "medium": [0.03, 0.031, 0.032, 0.03, 0.03]}
    ppo = {"easy": [0.04, 0.041, 0.042, 0.04, 0.04], "medium": [0.12, 0.121, 0.12, 0.12, 0.12]}
    records = records_of("pid", pid) + records_of("tdmpc2", tdmpc2) + records_of("ppo", ppo)
    section = across_seeds_section(records)
    assert "| 1 | pid/base (nominal) | 2 | 1 | 1.000 | [1.000, 1.000] |" in section
    # every tdmpc2 seed flies at about half the PID's RMSE on both settings
    row = next(line for line in section.splitlines() if "| tdmpc2/base (nominal) |" in line)
    assert 0.49 < float(row.split("|")[5]) < 0.56
    assert ("- **tdmpc2/base (nominal)** against the best of the paper's other controllers, "
            "pid/base (nominal): IQM " in section)
    assert "better: its interval lies below; P(better) = 1.00." in section
    slower = records_of("pid", pid) + records_of("tdmpc2", ppo) + records_of("ppo", tdmpc2)
    assert "worse: its interval lies above; P(better) = 0.00." in across_seeds_section(slower)
    # a controller beyond the paper is shown, but the paper's question leaves it out
    lqr = across_seeds_section(records + records_of("lqr", {"easy": [0.001], "medium": [0.002]}))
    assert "| lqr/base (nominal), ours beyond the paper | 2 | 1 |" in lqr
    assert "controllers, pid/base (nominal): IQM" in lqr
    # so is a variant of ours (a memory policy), even where it flies best
    gru = [{**r, "variant": "gru-caps"} for r in records_of("ppo", {"easy": [0.005] * 5,
                                                                     "medium": [0.01] * 5})]
    memory = across_seeds_section(records + gru)
    assert "| ppo/gru-caps (nominal), ours beyond the paper | 2 | 5 |" in memory
    assert "controllers, pid/base (nominal): IQM" in memory
    airframes = [{**r, "scenario": "airframes"} for r in records_of("pid", pid) + gru]
    ours = across_seeds_section(airframes)  # a scenario of ours: said once, in its title
    assert "#### Perturbed airframes (ours, beyond the paper)" in ours
    assert "| pid/base (nominal) | 2 | 1 |" in ours and "the paper's other" not in ours


def test_tables_name_the_preset_and_the_settings_a_run_was_given_with_set(tmp_path):
    from experiments.reports import write_markdown
    record = {"controller": "tdmpc2", "variant": "base", "train_scenario": "nominal",
              "scenario": "nominal", "level": "off", "refs": "easy", "n_seeds": 2, "rmse": 0.03,
              "roll_rmse": 0.03, "pitch_rmse": 0.02, "fluct": 0.001, "n_out_of_bounds": 0}
    plain = tmp_path / "plain.md"
    write_markdown([record], str(plain))
    assert "--set" not in plain.read_text() and "(set:" not in plain.read_text()
    changed = tmp_path / "changed.md"
    write_markdown([{**record, "overrides": {"eval_action": "prior"}}], str(changed))
    text = changed.read_text()
    assert ("**Ours, set with `--set` (not the paper's settings)**: tdmpc2/base: "
            "eval_action='prior'.") in text
    assert "| tdmpc2 | base (set: eval_action='prior') | nominal |" in text
    assert "Preset" not in text  # the records name none
    fast = tmp_path / "fast.md"
    write_markdown([{**record, "preset": "fast"}], str(fast))
    assert "Preset `fast`: **Ours, not the paper's settings**" in fast.read_text()


def test_figure_titles_carry_the_preset_note_and_the_set_overrides(tmp_path, monkeypatch):
    from experiments import figures, runner
    record = {"controller": "tdmpc2", "variant": "base", "train_scenario": "nominal",
              "policy_path": str(tmp_path / "run" / "policy")}
    (tmp_path / "run").mkdir()
    np.savez(tmp_path / "run" / "curves.npz", steps=np.arange(3),
             episode_return=np.ones((2, 3)), eval_rmse=np.ones((2, 3)))
    label = runner.figure_label("tiny", [record, {**record, "overrides": {"eval_action": "prior"}}])
    assert label == " [tiny preset: smoke run] [ours, --set: tdmpc2/base eval_action='prior']"
    assert runner.figure_label("paper", [record]) == ""
    titles = []
    monkeypatch.setattr(figures, "learning_curves",
                        lambda curves, path, ylabel, title: titles.append((title, sorted(curves))))
    runner.write_learning_curves([record], str(tmp_path), label)
    assert titles == [(f"trained on nominal{label}", ["tdmpc2/base"])] * 2


def test_set_reaches_the_trained_config_and_its_fingerprint(tmp_path, monkeypatch):
    """``--set`` overrides arrive in the run's config (so in its fingerprint and run directory)
    and in its records; captured where the runner would start training."""
    from experiments import runner
    seen = []

    class Stop(Exception):
        pass

    def capture(controller, setup, variant, run_dir, progress, log_metrics=None):
        seen.append((setup, run_dir))
        raise Stop
    monkeypatch.setattr(runner, "obtain", capture)
    for overrides in (None, {"ppo": {"learning_rate": 1e-3}}):
        with pytest.raises(Stop):
            runner.run_sweep("nominal", str(tmp_path), "tiny", algos=["ppo"], overrides=overrides)
    (plain, plain_dir), (changed, changed_dir) = seen
    assert float(changed.config.hyper.learning_rate) == 1e-3
    assert float(plain.config.hyper.learning_rate) != 1e-3
    assert plain.fingerprint() != changed.fingerprint() and plain_dir != changed_dir


def test_controllers_beyond_the_paper_get_their_own_tables_beside_the_pid():
    from experiments.reports import result_sections
    records = (records_of("pid", {"easy": [0.023], "medium": [0.062], "hard": [0.20]})
               + records_of("lqr", {"easy": [0.019], "medium": [0.052], "hard": [0.14]}))
    paper_table, *rest = [s for s in result_sections(records) if s.startswith("### No wind")]
    assert "| pid |" in paper_table and "lqr" not in paper_table
    beyond = next(s for s in result_sections(records) if s.startswith("## Ours, beyond the paper"))
    assert "Controllers the paper did not fly (lqr)" in beyond
    assert "| lqr (beyond the paper) | base | 1 | 3.55 | - | 14.00 |" in beyond
    assert "| pid | base | 1 | 4.25 |" in beyond
    assert not rest
    assert not any("beyond the paper" in s for s in result_sections(records[:3]))


def test_the_robustness_sweeps_runs_join_ours_beyond_the_paper():
    from experiments.reports import result_sections
    pid = records_of("pid", {"easy": [0.023], "medium": [0.062], "hard": [0.20]})
    gru = [{**r, "variant": "gru-caps", "train_scenario": "airframe_mix", "config_id": "gru"}
           for r in records_of("ppo", {"easy": [0.03] * 5, "medium": [0.07] * 5})]
    flown = [{**r, "scenario": "airframes", "level": "moderate"} for r in gru + pid[:2]]
    sections = result_sections(pid + gru + flown)
    paper_table = next(s for s in sections if s.startswith("### No wind"))
    assert "gru-caps" not in paper_table
    beyond = next(s for s in sections if s.startswith("## Ours, beyond the paper"))
    assert "robustness sweep" in beyond and "Controllers the paper did not fly" not in beyond
    assert "| ppo | gru-caps | airframe_mix | 5 | 0.030 | 0.070 | - |" in beyond
