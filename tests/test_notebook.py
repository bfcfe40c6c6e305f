"""The quickstart notebook runs top to bottom (tiny PPO budget), and what it prints is the
protocol's: the PID's easy row is the paper's, and PPO's line carries that PID value."""

import ast
import os
import re

import nbformat
import pytest
from nbclient import NotebookClient

from experiments.paper_values import NO_WIND

# Slow tier: the notebook, run whole in a kernel of its own (tests/conftest.py)
pytestmark = pytest.mark.slow

NOTEBOOK = os.path.join(os.path.dirname(__file__), "..", "notebooks", "quickstart.ipynb")


def test_quickstart_notebook_executes_and_prints_the_protocols_values(monkeypatch, tmp_path):
    monkeypatch.setenv("X8JAX_QUICKSTART_PPO_STEPS", "3072")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3",
                   resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors, errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.get("outputs", []))
    pid = ast.literal_eval(next(line for line in text.splitlines() if line.startswith("{'rmse'")))
    assert pid["rmse"] == pytest.approx(NO_WIND[("pid", "base")]["easy"][0], rel=0.03)
    assert pid["rmse"] == pytest.approx((pid["roll_rmse"] + pid["pitch_rmse"]) / 2, rel=1e-6)
    assert pid["n_out_of_bounds"] == 0 and 0 < pid["fluct"] < 0.01
    ppo = re.search(r"PPO easy avg RMSE ([0-9.]+) ± ([0-9.]+) \(PID ([0-9.]+)\)", text)
    assert ppo, text[-2000:]
    assert float(ppo[3]) == pytest.approx(pid["rmse"], abs=5e-5)
    assert 0 < float(ppo[1]) < 1 and float(ppo[2]) >= 0
