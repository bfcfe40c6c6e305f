"""``python -m experiments score`` and ``leaderboard``: any controller on the paper's protocol,
the numpy path against the sweeps' evaluation, and the commands' errors."""

import json

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from experiments.__main__ import main  # noqa: E402
from experiments.score import as_policy, leaderboard, score  # noqa: E402

NUMPY_PID = '''
import jax
import numpy as np
from x8jax import PID, PIDGains

act = jax.jit(PID.act)

def policy(obs):  # x8jax.PID as a plain callable of numpy observations
    return np.asarray(act(PIDGains(), (), obs, None)[0])

def three_outputs(obs):
    return np.zeros(3)
'''


@pytest.fixture(scope="module")
def controllers(tmp_path_factory):
    path = tmp_path_factory.mktemp("controllers") / "numpy_pid.py"
    path.write_text(NUMPY_PID)
    return str(path)


def test_the_pid_as_a_numpy_callable_scores_as_the_sweeps_fly_it(controllers, tmp_path):
    """Reduced protocol (the first 2 medium targets, 2000 steps): the Gymnasium path's numbers
    are the jitted evaluation's, to 4 digits. The full protocol: the slow test below."""
    result = score(f"{controllers}:policy", refs=["medium"], kind="numpy", num_targets=2,
                   out_dir=str(tmp_path))
    yours, pid = result["rows"][:2]
    assert result["kind"] == "numpy" and pid["controller"].startswith("PID")
    for metric in ("medium_rmse", "medium_fluct"):
        assert yours[metric] == pytest.approx(pid[metric], rel=1e-4), metric
    assert yours["medium_n_out_of_bounds"] == pid["medium_n_out_of_bounds"]
    assert len(result["rows"]) == 2  # no published rows beside a reduced protocol
    assert json.loads((tmp_path / "score.json").read_text())["rows"][0] == yours
    assert (tmp_path / "score.csv").read_text().startswith("controller,source,medium_rmse")


@pytest.mark.slow  # the full protocol through the Gymnasium vector env: 150,000 steps
def test_the_pid_as_a_numpy_callable_gives_the_sweeps_pid_numbers(controllers, tmp_path):
    from experiments.runner import evaluate_key_sets
    import jax
    import jax.numpy as jnp
    from x8jax import PID, PIDGains
    result = score(f"{controllers}:policy", kind="numpy", out_dir=str(tmp_path))
    yours = result["rows"][0]
    gains = jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains())
    for refs in ("easy", "medium", "hard"):
        sweep = evaluate_key_sets(PID, gains, "nominal", "off", refs, 1)  # the pid sweep's
        assert f"{yours[f'{refs}_rmse']:.4f}" == f"{sweep['rmse']:.4f}", refs
        assert f"{yours[f'{refs}_fluct']:.5f}" == f"{sweep['fluct']:.5f}", refs
        assert yours[f"{refs}_n_out_of_bounds"] == sweep["n_out_of_bounds"]
    assert any(r["controller"] == "paper: pid base" for r in result["rows"])


def test_kinds_are_told_apart_and_bad_policies_are_named(controllers, capsys):
    assert as_policy("x8jax:PID")[0] == "policy"
    assert as_policy("examples/my_controller.py:policy")[0] == "numpy"
    for argv, message in (
            (["--policy", "no_such_module_x:f"], "cannot import module 'no_such_module_x'"),
            (["--policy", "missing.py:f"], "no file missing.py"),
            (["--policy", "x8jax"], "expected MODULE:NAME or path/to/file.py:NAME"),
            (["--policy", f"{controllers}:nothing"], "has no 'nothing'"),
            (["--policy", f"{controllers}:three_outputs", "--kind", "numpy", "--refs",
              "easy"], "the action has shape (3,); expected (2,)"),
            (["--policy", "x8jax:PID", "--refs", "easiest"], "unknown reference set 'easiest'"),
            (["--policy", "x8jax:PID", "--level", "severe"], "the nominal scenario has no wind"),
            (["--policy", "x8jax:PID", "--scenario", "storm"], "unknown scenario 'storm'"),
            (["--policy", "x8jax:PID", "--kind", "torch"], "--kind 'torch': choose one of")):
        assert main(["score", *argv, "--out", "/tmp/x8jax-score-unused"]) == 2, argv
        assert message in capsys.readouterr().err, message


def test_jax_functions_are_traced_and_their_shape_checked():
    kind, policy, params = as_policy("examples.jax_controller:policy")
    assert kind == "jax" and params.shape == (1,)
    obs = np.zeros(14, np.float32)
    obs[6] = 0.1  # a roll error
    action, _ = policy.act(params[0], policy.init(None), obs, None)
    assert action.shape == (2,) and float(action[0]) > 0  # rolls towards the target
    with pytest.raises(ValueError, match=r"the action has shape \(14,\); expected \(2,\)"):
        as_policy("jax.numpy:tanh", "jax")  # obs -> obs


def test_leaderboard_lists_the_paper_ours_and_scored_controllers(tmp_path):
    record = {"policy": "examples/my_controller.py:policy", "kind": "numpy",
              "scenario": "nominal", "level": "off", "refs": ["easy", "medium", "hard"],
              "num_steps": 2000, "num_targets": None,
              "rows": [{f"{r}_{m}": v for r in ("easy", "medium", "hard")
                        for m, v in (("rmse", 0.05), ("fluct", 0.001),
                                     ("n_out_of_bounds", 0))}]}
    (tmp_path / "2026-01-01-score-mine.json").write_text(json.dumps(record))
    text = leaderboard(str(tmp_path))
    assert "| the paper's tdmpc2 avp |" in text and "LQR, gain-scheduled (ours)" in text
    assert "`examples/my_controller.py:policy`" in text
    rows = [line.split(" | ") for line in text.splitlines() if line[:3].strip("| ").isdigit()]
    nominal = [float(cells[2]) for cells in rows]
    from experiments.paper_values import NO_WIND
    from experiments.published import NO_WIND_OURS
    assert len(rows) == len(NO_WIND) + len(NO_WIND_OURS) + 1  # paper, ours, scored
    assert nominal == sorted(nominal)
    assert 0.05 in nominal


@pytest.mark.parametrize("command", ["score", "leaderboard", "fly"])
def test_new_commands_have_help(command, capsys):
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    assert "--out" in capsys.readouterr().out


def test_the_published_leaderboard_is_the_generated_one():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    assert (root / "docs/leaderboard.md").read_text() == leaderboard(str(root / "docs/results"))
