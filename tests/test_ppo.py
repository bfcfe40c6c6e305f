"""PPO on a tiny budget: it learns, it is reproducible, seeds and hyperparameters vmap, CAPS
smooths and a saved policy evaluates as before (the experiments command that trains it:
tests/test_experiments_cli.py)."""

import numpy as np
import pytest

from model_free_checks import (check_api_boundaries_fail_clearly, check_deterministic_and_bounded,
                               check_frozen_learning_rate, check_improves,
                               check_same_bits_beside_other_partners,
                               check_saved_policy_evaluates_identically, final, models,
                               module_fixtures)
from x8jax import make_params
from x8jax.agents import ppo

# A short no-wind task: 4 s episodes, 82k steps per model.
TASK = make_params("nominal", max_steps=400)
TINY = {"num_envs": 8, "num_steps": 256, "total_timesteps": 8 * 256 * 40, "num_minibatches": 8,
        "update_epochs": 10, "eval_every": 10, "eval_steps": 400, "eval_targets": 2,
        "learning_rate": 1e-3}
CONFIG = ppo.PPOConfig.preset("paper", **TINY)
# Models trained together: two seeds plain, the same two with CAPS (strong, so that the effect
# shows within the tiny budget), the first with learning rate 0.
KEYS, HYPERS = models(CONFIG, (1, 2164), caps=300.0, frozen_lr="learning_rate")


trainer, trained, together = module_fixtures(lambda: ppo.make_trainer(CONFIG, TASK), KEYS,
                                             HYPERS)


def test_training_improves_on_the_untrained_policy(together):
    # 0.8: training is chaotic in the float rounding, which differs between CPUs. With the same
    # keys both seeds were below 0.6 of their untrained RMSE on the Intel Xeon (AVX-512) this
    # test was written on, and at 0.36 and 0.75 on an AMD EPYC (2026-12-20).
    check_improves(together, 0.8)


def test_learning_rate_is_swept_per_model(together):
    check_frozen_learning_rate(together, moved_by=0.05)


def test_caps_lowers_the_actuation_fluctuation(together):
    fluct = final(together, "eval_fluct")
    assert np.all(fluct[2:4] < fluct[0:2]), fluct
    assert np.all(final(together, "caps_loss")[2:4] < final(together, "caps_loss")[0:2])


@pytest.mark.slow  # trains the module's program a second time
def test_same_key_same_bits_whatever_is_trained_beside_it(trained):
    check_same_bits_beside_other_partners(trained[0], KEYS, HYPERS, trained[1])


def test_policy_is_deterministic_and_clipped(together):
    check_deterministic_and_bounded(ppo.POLICY, together)


def test_api_boundaries_fail_clearly(trainer, together):
    check_api_boundaries_fail_clearly(trainer, together)


def test_saved_policy_evaluates_identically(together, tmp_path):
    check_saved_policy_evaluates_identically("ppo", ppo.POLICY, CONFIG, together, TASK, tmp_path)


def test_gae_bootstraps_a_truncation_from_its_final_or_the_next_episodes_observation():
    """Three environments over 6 steps: one without an end, one truncated at step 2, one
    terminated at step 3; each `truncation_bootstrap` rule against a plain loop of its
    definition (the paper's code's loop for "next_episode")."""
    steps, envs, gamma, lam = 6, 3, 0.9, 0.8
    rng = np.random.default_rng(0)
    done, terminated = np.zeros((steps, envs), bool), np.zeros((steps, envs), bool)
    done[2, 1] = True
    done[3, 2] = terminated[3, 2] = True
    traj = {"reward": rng.normal(size=(steps, envs)), "value": rng.normal(size=(steps, envs)),
            "final_value": rng.normal(size=(steps, envs)), "done": done,
            "terminated": terminated}
    traj = {k: v.astype(np.float32) if v.dtype == np.float64 else v for k, v in traj.items()}
    last_value = rng.normal(size=envs).astype(np.float32)
    hyper = ppo.PPOHyper(gamma=gamma, gae_lambda=lam)
    for rule in ppo.TRUNCATION_BOOTSTRAPS:
        advantage, returns = ppo.advantages_and_returns(traj, last_value, hyper, rule)
        expected = np.zeros((steps, envs))
        for e in range(envs):
            trace = 0.0
            for t in reversed(range(steps)):
                following = traj["value"][t + 1, e] if t + 1 < steps else last_value[e]
                if rule == "final_obs":
                    next_value = traj["final_value"][t, e] if done[t, e] else following
                    stop = done[t, e]
                else:
                    next_value, stop = following, terminated[t, e]
                delta = (traj["reward"][t, e] + gamma * next_value * (1 - terminated[t, e])
                         - traj["value"][t, e])
                trace = expected[t, e] = delta + gamma * lam * (1 - stop) * trace
        np.testing.assert_allclose(advantage, expected, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(returns, expected + traj["value"], rtol=1e-5, atol=1e-6)
    # The two rules differ at the truncation only: the same where no episode was truncated.
    final, paper = (np.asarray(ppo.advantages_and_returns(traj, last_value, hyper, rule)[0])
                    for rule in ppo.TRUNCATION_BOOTSTRAPS)
    np.testing.assert_allclose(final[:, [0, 2]], paper[:, [0, 2]], rtol=1e-6)
    assert np.all(np.abs(final[:3, 1] - paper[:3, 1]) > 1e-3)
    with np.testing.assert_raises_regex(ValueError, "unknown truncation_bootstrap 'reset'.*"
                                        "'final_obs', 'next_episode'"):
        ppo.PPOConfig.preset("tiny", truncation_bootstrap="reset")
