"""What the PPO and SAC tests check alike, each on its own tiny budget: models trained together in
one program (seeds and hyperparameters vmapped), the same key giving the same bits whatever is
trained beside it, deterministic bounded actions, and a saved policy evaluating exactly as
before."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import targets_rad
from x8jax.agents import checkpoint
from x8jax.agents.trainer import stack_trees, train_from
from x8jax.task.evaluate import make_evaluate


def models(config, seeds, caps: float, frozen_lr: str):
    """Keys and a hyperparameter batch: the seeds plain, the seeds with CAPS ``caps``, and the
    first seed with ``frozen_lr`` at 0 (it must keep its initial policy)."""
    changes = ([{}] * len(seeds) + [{"caps_lambda": caps}] * len(seeds) + [{frozen_lr: 0.0}])
    chosen = list(seeds) * 2 + [seeds[0]]
    keys = jnp.stack([jax.random.PRNGKey(seed) for seed in chosen])
    return keys, stack_trees([config.hyper.replace(**c) for c in changes])


def module_fixtures(make_trainer, keys, hypers):
    """The fixtures ``trainer``, ``trained`` (the jitted, vmapped train and its result on host)
    and ``together`` (that result), built once per test module."""
    @pytest.fixture(scope="module")
    def trainer():
        return make_trainer()

    @pytest.fixture(scope="module")
    def trained(trainer):
        train_all = jax.jit(jax.vmap(train_from(trainer)))
        return train_all, jax.device_get(train_all(keys, hypers))

    @pytest.fixture(scope="module")
    def together(trained):
        return trained[1]

    return trainer, trained, together


def final(result, name):
    return np.asarray(result["metrics"][name])[:, -1]


def check_improves(result, factor: float):
    """The plain seeds' final evaluation RMSE is below ``factor`` x their untrained one."""
    untrained = np.asarray(result["eval_untrained"]["eval_rmse"])
    trained = final(result, "eval_rmse")
    assert np.all(trained[:2] < factor * untrained[:2]), (trained, untrained)


def check_frozen_learning_rate(result, moved_by: float):
    """The last model (a learning rate 0) kept its initial policy; the first one moved."""
    untrained = np.asarray(result["eval_untrained"]["eval_rmse"])
    trained = final(result, "eval_rmse")
    assert trained[-1] == pytest.approx(untrained[-1], abs=1e-6)
    assert abs(trained[0] - untrained[0]) > moved_by


def check_same_bits_beside_other_partners(train_all, keys, hypers, result):
    """The same program run again with the second model's key replaced: every other model ends
    with the same bits (the same key gives the same result, and a model depends on nothing
    trained beside it), while the second one changes."""
    other = jax.device_get(train_all(keys.at[1].set(jax.random.PRNGKey(7)), hypers))
    kept = np.arange(keys.shape[0]) != 1
    chex.assert_trees_all_equal(jax.tree.map(lambda x: x[kept], result),
                                jax.tree.map(lambda x: x[kept], other), strict=True)
    assert not np.allclose(result["metrics"]["episode_return"][1],
                           other["metrics"]["episode_return"][1], equal_nan=True)


def check_deterministic_and_bounded(policy, result):
    params = jax.tree.map(lambda x: x[0], result["policy_params"])
    obs = jnp.linspace(-3.0, 3.0, 14) * 20.0
    a1, _ = policy.act(params, (), obs, jax.random.PRNGKey(0))
    a2, _ = policy.act(params, (), obs, jax.random.PRNGKey(1))
    chex.assert_trees_all_equal(a1, a2)
    assert a1.shape == (2,) and np.all(np.abs(np.asarray(a1)) <= 1.0)


def check_api_boundaries_fail_clearly(trainer, result):
    """A batch of keys handed to one model's ``init``, or an observation of the wrong size
    handed to the policy, fails at once with a message that says so."""
    with pytest.raises(AssertionError, match="one PRNG key per model"):
        trainer.init(jnp.stack([jax.random.PRNGKey(0)] * 2), trainer.default_hyper)
    params = jax.tree.map(lambda x: x[0], result["policy_params"])
    with pytest.raises(AssertionError, match="acts on 14-value observations"):
        trainer.policy.act(params, (), jnp.zeros(13), None)


def check_saved_policy_evaluates_identically(algorithm, policy, config, result, env_params,
                                             path):
    params = jax.tree.map(lambda x: x[:2], result["policy_params"])
    checkpoint.save_policy(str(path), algorithm, config, params, {"variant": "base"})
    saved = checkpoint.load_policy(str(path))
    assert saved.config == config and saved.metadata == {"variant": "base"}
    assert saved.policy is policy
    evaluate = make_evaluate(saved.policy, 300)
    targets, key = jnp.asarray(targets_rad("easy")[:3]), jax.random.PRNGKey(0)
    chex.assert_trees_all_equal(jax.device_get(evaluate(params, env_params, targets, key)),
                                jax.device_get(evaluate(saved.params, env_params, targets, key)))
    with pytest.raises(ValueError, match="no saved policy"):
        checkpoint.load_policy(str(path / "missing"))
