"""Nothing breaks quietly: a training run that goes non-finite stops at the chunk where it did,
naming the model, key, iterations and leaf, with its checkpoint at the last good chunk; the
progress lines carry an ETA; a million random-action env steps over every setting stay finite."""

import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import PID
from x8jax.agents.host_loop import _eta_text, run_training
from x8jax.agents.trainer import Trainer

BAD_ITERATION, BAD_MODEL = 5, 1


def diverging_trainer(bad_leaf: str = "weights") -> Trainer:
    """A trainer whose model ``BAD_MODEL`` puts NaN into ``state[bad_leaf]`` (or an infinite
    ``loss`` metric) on iteration ``BAD_ITERATION``; model 0 stays finite."""
    def init(key, model):
        return {"weights": jnp.zeros(3), "model": model, "step": jnp.asarray(0)}, {}

    def update(state, i):
        broken = (i == BAD_ITERATION) & (state["model"] == BAD_MODEL)
        weights = state["weights"] + 1.0
        if bad_leaf == "weights":
            weights = jnp.where(broken, weights.at[1].set(jnp.nan), weights)
        loss = jnp.where(broken & (bad_leaf == "loss"), jnp.inf, 0.5)
        return ({**state, "weights": weights, "step": state["step"] + 1},
                {"episode_return": -1.0 * i, "loss": loss, "unused": jnp.nan})

    return Trainer(init=init, update=update, policy_params=lambda s: s["weights"], policy=PID,
                   num_iterations=10, env_steps_per_iteration=100, env_steps_init=0,
                   default_hyper=0)


KEYS, MODELS = jnp.stack([jax.random.PRNGKey(3), jax.random.PRNGKey(4)]), jnp.arange(2)


@pytest.mark.parametrize("bad_leaf,named", [("weights", "state['weights']"),
                                            ("loss", "metrics['loss'] (infinite)")])
def test_a_diverging_model_stops_the_run_naming_it_with_the_last_good_chunk_saved(
        tmp_path, bad_leaf, named):
    path = str(tmp_path / "progress.npz")
    with pytest.raises(FloatingPointError) as error:
        run_training(diverging_trainer(bad_leaf), KEYS, MODELS, progress=None, chunk=2,
                     checkpoint=path)
    text = str(error.value)
    assert "iterations 4..5" in text and f"model(s) [{BAD_MODEL}]" in text
    assert f"key {np.asarray(KEYS[BAD_MODEL]).tolist()}" in text and named in text
    assert "model 0" not in text and "'unused'" not in text  # NaN alone marks "no value"
    with np.load(path) as saved:  # iterations 0-3 were good, 4-5 were not saved
        assert json.loads(saved["position"].tobytes()) == {"next_iteration": 4}
        paths = [p for p, _, _ in json.loads(saved["layout"].tobytes())]
        weights = saved["leaf_%05d" % paths.index("[0]['weights']")]
    np.testing.assert_array_equal(weights, np.full((2, 3), 4.0))


def test_progress_lines_carry_an_eta():
    lines = []
    run_training(diverging_trainer("none"), KEYS, MODELS, progress=lines.append, chunk=2,
                 print_every_s=0.0)
    assert len(lines) == 5
    assert "ETA" not in lines[0] and "ETA" not in lines[-1]  # not timed yet; done
    assert all(re.search(r", ETA \d+ s(,|$)", line) for line in lines[1:-1]), lines
    assert _eta_text(30, 10, 20.0) == ", ETA 1 min 00 s"
    assert _eta_text(10, 5, 1.0) == ", ETA 2 s"
    assert _eta_text(7200, 1, 1.0) == ", ETA 2 h 00 min"
    assert _eta_text(0, 5, 1.0) == "" and _eta_text(5, 0, 0.0) == ""


@pytest.mark.slow  # a soak: a million steps
def test_a_million_random_steps_over_every_setting_stay_finite():
    """`benchmarks.fuzz` at 1e6 steps: every scenario and level, mixes included, one program
    (the rows-only auto-reset, whose batching rule also meets batched settings here)."""
    from benchmarks.fuzz import SETTINGS, fuzz
    results = fuzz(1_000_000, batch=32, all_switches=True, auto_reset="rows")
    assert list(results) == list(SETTINGS)
    assert sum(r["steps"] for r in results.values()) >= 1_000_000
    for name, r in results.items():
        assert r["nonfinite_steps"] == 0, (name, r)
        assert r["episodes"] >= 32  # every env flew past its 2000 steps and was reset
        assert r["out_of_bounds_episodes"] <= r["episodes"]
        assert all(np.isfinite(r["worst_rates"])) and max(r["worst_rates"]) > 0.1, (name, r)
