"""The published study (docs/results/paper-fast) against the code that made it.

Its records must be what today's `run paper --preset fast` (and `run robustness`, ours, into the
same folder) would resume from: each carries the config id that the current presets give its
run, so a change to a preset that leaves the folder stale fails here until the runs it touches
are trained again; beside each record stand the
paper's own numbers, `summary.csv` holds the same rows, every row of the paper's Tables 5-6
and Figures 4-5 is there, and the README shows the report's no-wind table.
"""

import csv
import json
from pathlib import Path

import pytest

from experiments import sweeps
from experiments.controllers import run_setup
from experiments.paper_values import (GUSTS, NO_WIND, TURBULENCE, WIND_VARIANT, paper_trained_on,
                                      paper_value)
from x8jax.sim.wind import LEVELS

FOLDER = Path(__file__).resolve().parents[1] / "docs" / "results" / "paper-fast"
PRESET = "fast"


@pytest.fixture(scope="module")
def records() -> list:
    with open(FOLDER / "summary.json") as f:
        return json.load(f)


def run_name(record: dict) -> tuple:
    return record["controller"], record["variant"], record["train_scenario"]


def test_every_record_carries_the_config_id_of_its_run_today(records):
    algos = sorted({record["controller"] for record in records})  # the paper's and ours
    runs = {(r.controller, r.variant, r.train_scenario): r
            for r in sweeps.expand("paper", algos) + sweeps.expand("robustness")}
    assert records and {record["preset"] for record in records} == {PRESET}
    published = {run_name(record): record["config_id"] for record in records}
    for name, config_id in published.items():
        assert name in runs, f"{name} is no run of the paper or robustness sweep"
        assert "overrides" not in next(r for r in records if run_name(r) == name), name
        _, _, setup = run_setup(runs[name], PRESET)
        assert setup.fingerprint() == config_id, (
            f"{name}: published with config {config_id}, today's {PRESET} preset gives "
            f"{setup.fingerprint()}; train it again into {FOLDER}")
    for record in records:  # one id per run, the evaluations of a run share it
        assert record["config_id"] == published[run_name(record)]


def test_each_record_stands_beside_the_papers_number_and_the_csv_holds_them(records):
    with open(FOLDER / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(records)
    keys = ("controller", "variant", "train_scenario", "scenario", "level", "refs")
    by_key = {tuple(row[k] for k in keys): row for row in rows}
    assert len(by_key) == len(rows), "two rows of summary.csv name the same evaluation"
    for record in records:
        row = by_key[tuple(record[k] for k in keys)]
        assert float(row["rmse"]) == pytest.approx(record["rmse"], rel=1e-12)
        paper = paper_value(record["controller"], record["variant"], record["scenario"],
                            record["level"], record["refs"]) if paper_trained_on(record) else {}
        assert record.get("paper_rmse") == paper.get("paper_rmse"), tuple(record[k] for k in keys)
        if paper.get("paper_rmse") is not None:
            assert float(row["paper_rmse"]) == paper["paper_rmse"]


def test_the_readme_shows_the_reports_no_wind_table():
    """The README's results table is the published report's Tables 5-6, line for line, so a
    rerun that changes a number leaves the README wrong here until it is copied again."""
    report = (FOLDER / "report.md").read_text()
    table = report.split("### No wind (the paper's Tables 5 and 6, values x 1e-2)\n\n", 1)[1]
    table = table.split("\n\n", 1)[0]
    for controller, variant in NO_WIND:
        assert f"| {controller} | {variant} |" in table, (controller, variant)
    readme = (FOLDER.parents[2] / "README.md").read_text()
    assert table in readme


def test_every_row_of_the_papers_tables_and_wind_figures_is_published(records):
    published = {(r["controller"], r["variant"], r["scenario"], r["level"], r["refs"])
                 for r in records if r.get("paper_rmse") is not None}
    wanted = {(c, v, "nominal", "off", refs) for (c, v), rows in NO_WIND.items() for refs in rows}
    for scenario, table in (("turbulence", TURBULENCE), ("gusts", GUSTS)):
        wanted |= {(c, WIND_VARIANT[c], scenario, level, refs)
                   for c, by_refs in table.items() for refs in by_refs for level in LEVELS}
    assert len(wanted) == 9 * 3 + 2 * 4 * 2 * 4  # Tables 5-6; Figures 4-5: 4 agents, 2 sets
    assert sorted(wanted - published) == []


def test_the_leaderboards_rows_from_this_folder_are_its_records(records):
    """`experiments.published` copies the TD-MPC2 rows from this folder: they must be its
    numbers, to the digits shown."""
    from experiments.published import NO_WIND_OURS
    copied = {label: rows for label, (source, rows) in NO_WIND_OURS.items()
              if source == "paper-fast/README.md"}
    variants = {"TD-MPC2 `fast` (ours), 5 seeds": "base",
                "TD-MPC2 AVP `fast` (ours), 5 seeds": "avp"}
    assert sorted(copied) == sorted(variants)
    for label, rows in copied.items():
        for refs, (rmse, fluct, out_of_bounds) in rows.items():
            record = next(r for r in records if (r["controller"], r["variant"], r["scenario"],
                                                 r["refs"]) == ("tdmpc2", variants[label],
                                                                "nominal", refs))
            assert (rmse, fluct, out_of_bounds) == (round(record["rmse"], 4),
                                                    round(record["fluct"], 4),
                                                    record["n_out_of_bounds"]), (label, refs)
