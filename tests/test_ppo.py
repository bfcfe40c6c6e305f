"""PPO on a tiny budget: it learns, it is reproducible, seeds and hyperparameters vmap, CAPS
smooths, a saved policy evaluates as before, and the experiments command trains it."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import make_params, targets_rad
from x8jax.agents import checkpoint, ppo
from x8jax.agents.common import run_training, stack_trees, train_from
from x8jax.evaluate import make_evaluate

# A short no-wind task: 4 s episodes, 82k steps per model.
TASK = make_params("nominal", max_steps=400)
TINY = {"num_envs": 8, "num_steps": 256, "total_timesteps": 8 * 256 * 40, "num_minibatches": 8,
        "update_epochs": 10, "eval_every": 10, "eval_steps": 400, "eval_targets": 2,
        "learning_rate": 1e-3}
CONFIG = ppo.PPOConfig.preset("paper", **TINY)
SEEDS = (1, 2164)
CAPS = 300.0  # strong, so that the effect shows within the tiny budget
# Models trained together: two seeds plain, the same two with CAPS, one with learning rate 0.
MODELS = [(SEEDS[0], {}), (SEEDS[1], {}), (SEEDS[0], {"caps_lambda": CAPS}),
          (SEEDS[1], {"caps_lambda": CAPS}), (SEEDS[0], {"learning_rate": 0.0})]
KEYS = jnp.stack([jax.random.PRNGKey(seed) for seed, _ in MODELS])
HYPERS = stack_trees([CONFIG.hyper.replace(**changes) for _, changes in MODELS])


@pytest.fixture(scope="module")
def trainer():
    return ppo.make_trainer(CONFIG, TASK)


@pytest.fixture(scope="module")
def train_all(trainer):
    return jax.jit(jax.vmap(train_from(trainer)))


@pytest.fixture(scope="module")
def together(train_all):
    return jax.device_get(train_all(KEYS, HYPERS))


def final(result, name):
    return np.asarray(result["metrics"][name])[:, -1]


def test_training_improves_on_the_untrained_policy(together):
    untrained = np.asarray(together["eval_untrained"]["eval_rmse"])
    trained = final(together, "eval_rmse")
    assert np.all(trained[:2] < 0.6 * untrained[:2]), (trained, untrained)


def test_learning_rate_is_swept_per_model(together):
    """The model with learning rate 0 keeps its initial policy; the others moved."""
    untrained = np.asarray(together["eval_untrained"]["eval_rmse"])
    trained = final(together, "eval_rmse")
    assert trained[4] == pytest.approx(untrained[4], abs=1e-6)
    assert abs(trained[0] - untrained[0]) > 0.05


def test_caps_lowers_the_actuation_fluctuation(together):
    fluct = final(together, "eval_fluct")
    assert np.all(fluct[2:4] < fluct[0:2]), fluct
    assert np.all(final(together, "caps_loss")[2:4] < final(together, "caps_loss")[0:2])


def test_same_key_same_result(train_all, together):
    again = jax.device_get(train_all(KEYS, HYPERS))
    for a, b in zip(jax.tree.leaves(together), jax.tree.leaves(again)):
        np.testing.assert_array_equal(a, b)


def test_a_seed_trained_alone_matches_it_trained_with_others(trainer, together):
    """The host loop (chunked, with progress) on one model against the vmapped single program:
    the same random streams and updates. Two compilations round differently (~1e-7), which
    training amplifies, so the early iterations agree tightly and the end result closely.
    Any chunking gives bit-identical results."""
    lines = []
    alone, timing = run_training(trainer, KEYS[:1], jax.tree.map(lambda x: x[:1], HYPERS),
                                 progress=lines.append, chunk=7)
    assert lines and "env-steps/s" in lines[-1] and timing["env_steps_per_model"] == 81920
    for name in ("v_loss", "entropy", "approx_kl", "reward_scale"):
        np.testing.assert_allclose(np.asarray(alone["metrics"][name])[0, :5],
                                   together["metrics"][name][0, :5], rtol=1e-3)
    np.testing.assert_allclose(final(alone, "eval_rmse")[0], final(together, "eval_rmse")[0],
                               rtol=0.2)
    rechunked, _ = run_training(trainer, KEYS[:1], jax.tree.map(lambda x: x[:1], HYPERS),
                                progress=None, chunk=40)
    for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(rechunked)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_policy_is_deterministic_and_clipped(together):
    params = jax.tree.map(lambda x: x[0], together["policy_params"])
    obs = jnp.linspace(-3.0, 3.0, 14) * 20.0
    a1, _ = ppo.POLICY.act(params, (), obs, jax.random.PRNGKey(0))
    a2, _ = ppo.POLICY.act(params, (), obs, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(a1, a2)
    assert a1.shape == (2,) and np.all(np.abs(np.asarray(a1)) <= 1.0)


def test_saved_policy_evaluates_identically(together, tmp_path):
    params = jax.tree.map(lambda x: x[:2], together["policy_params"])
    checkpoint.save_policy(str(tmp_path), "ppo", CONFIG, params, {"variant": "base"})
    saved = checkpoint.load_policy(str(tmp_path))
    assert saved.config == CONFIG and saved.metadata == {"variant": "base"}
    evaluate = make_evaluate(saved.policy, 300)
    targets, key = jnp.asarray(targets_rad("easy")[:3]), jax.random.PRNGKey(0)
    before = jax.device_get(evaluate(params, TASK, targets, key))
    after = jax.device_get(evaluate(saved.params, TASK, targets, key))
    for name in before:
        np.testing.assert_array_equal(before[name], after[name])
    with pytest.raises(ValueError, match="no saved policy"):
        checkpoint.load_policy(str(tmp_path / "missing"))


def test_experiments_command_trains_and_records_ppo(tmp_path):
    from experiments.__main__ import main
    out = tmp_path / "out"
    assert main(["run", "nominal", "--algos", "pid,ppo", "--variants", "base", "--preset",
                 "tiny", "--seeds", "2", "--out", str(out)]) == 0
    records = json.loads((out / "summary.json").read_text())
    assert {(r["controller"], r["variant"], r["refs"]) for r in records} == {
        (c, "base", refs) for c in ("pid", "ppo") for refs in ("easy", "medium", "hard")}
    record = next(r for r in records if r["controller"] == "ppo")
    assert record["n_seeds"] == 2 and record["train_env_steps"] == 2048
    assert record["train_seeds"] == [1, 2164] and record["paper_rmse"] == 0.0313
    assert record["policy_path"].startswith(str(out / "runs" / "ppo-base-nominal-tiny-2seeds-"))
    saved = checkpoint.load_policy(record["policy_path"])
    assert jax.tree.leaves(saved.params)[0].shape[0] == 2
    assert "ppo" in (out / "summary.md").read_text()
    report = (out / "report.md").read_text()
    assert "preset `tiny`" in report and "| ppo | base | nominal | 2 | 2,048 |" in report
    curve = out / "figures" / "learning_eval_rmse_nominal.png"
    assert f"]({curve.relative_to(out)})" in report and curve.stat().st_size > 10_000
