"""The robustness sweep's tables and figure (ours): every run keyed by what it was trained on,
the paper's layouts and values kept to the paper's own training."""

import os

from experiments import figures
from experiments.paper_values import paper_trained_on
from experiments.tables import no_wind_tables, robustness_tables, wind_table


def record(variant, train, scenario, level, refs, rmse, seeds=True):
    return {"controller": "ppo", "variant": variant, "train_scenario": train,
            "scenario": scenario, "level": level, "refs": refs, "rmse": rmse, "rmse_sem": 0.001,
            "n_seeds": 5, "fluct": 0.01, "roll_rmse": rmse, "pitch_rmse": rmse,
            "n_out_of_bounds": 0, **({"train_seeds": [1, 2]} if seeds else {})}


RECORDS = [record("caps", "nominal", "nominal", "off", "easy", 0.031),
           record("caps", "nominal", "gusts", "severe", "easy", 0.250),
           record("caps", "gusts_mix", "gusts", "severe", "easy", 0.210),
           record("gru-caps", "gusts_mix", "gusts", "severe", "easy", 0.180),
           record("gru-caps", "gusts_mix", "nominal", "off", "easy", 0.040),
           record("gru-caps", "gusts_mix", "airframes", "severe", "medium", 0.090),
           record("caps", "airframe_mix", "airframes", "moderate", "easy", 0.033),
           record("caps", "airframe_mix", "nominal", "off", "easy", 0.035),
           record("caps", "nominal", "nominal", "off", "hard", 0.150),
           record("caps", "airframe_mix", "nominal", "off", "hard", 0.170)]


def test_paper_layouts_keep_only_the_papers_training():
    assert [paper_trained_on(r) for r in RECORDS] == [True, False, True, False, False, False,
                                                      False, False, True, False]
    gusts = wind_table(RECORDS, "gusts")  # a memory variant is ours, trained on the mix or not
    assert "0.2100" in gusts and "0.1800" not in gusts and "0.2500" not in gusts
    no_wind = no_wind_tables(RECORDS)
    assert "15.00 ± 0.10" in no_wind and "17.00" not in no_wind
    pid = {**record("caps", "nominal", "gusts", "light", "easy", 0.03, seeds=False),
           "controller": "pid", "variant": "base"}
    assert paper_trained_on(pid)  # a designed controller flies every wind untrained


def test_robustness_tables_give_each_run_its_own_row():
    text = robustness_tables(RECORDS)
    rows = {line.split(" | ")[1] + "/" + line.split(" | ")[2]: line for line in text.splitlines()
            if line.startswith("| ppo")}
    assert set(rows) >= {"caps/airframe_mix", "gru-caps/gusts_mix"}
    gru = [line for line in text.splitlines() if line.startswith("| ppo | gru-caps")]
    assert any("0.180 ± 0.001" in line for line in gru)  # gusts, severe, easy
    assert any("- / 0.090 ± 0.001" in line for line in gru)  # airframes, severe, medium
    airframes = text[text.index("Perturbed airframes"):]
    mix = next(line for line in airframes.splitlines() if "airframe_mix" in line)
    assert mix.split(" | ")[4].startswith("0.035")  # "off": the nominal-airframe record
    assert "| paper pid | base | - | - | 0.023 / 0.061" in text
    assert "| paper ppo | caps | gusts_mix | 5 | 0.034 / 0.079" in text
    assert robustness_tables([r for r in RECORDS if r["scenario"] != "airframes"]) == ""


def test_robustness_figure_is_drawn_from_the_records(tmp_path):
    path = str(tmp_path / "robustness_bars.png")
    assert figures.robustness_bars(RECORDS, path, " [test]")
    assert os.path.getsize(path) > 10_000
    assert not figures.robustness_bars(RECORDS[:5], str(tmp_path / "none.png"))
