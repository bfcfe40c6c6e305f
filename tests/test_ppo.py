"""PPO on a tiny budget: it learns, it is reproducible, seeds and hyperparameters vmap, CAPS
smooths and a saved policy evaluates as before (the experiments command that trains it:
tests/test_experiments_cli.py)."""

import numpy as np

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


def test_same_key_same_bits_whatever_is_trained_beside_it(trained):
    check_same_bits_beside_other_partners(trained[0], KEYS, HYPERS, trained[1])


def test_policy_is_deterministic_and_clipped(together):
    check_deterministic_and_bounded(ppo.POLICY, together)


def test_api_boundaries_fail_clearly(trainer, together):
    check_api_boundaries_fail_clearly(trainer, together)


def test_saved_policy_evaluates_identically(together, tmp_path):
    check_saved_policy_evaluates_identically("ppo", ppo.POLICY, CONFIG, together, TASK, tmp_path)
