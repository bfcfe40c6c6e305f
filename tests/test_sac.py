"""SAC on a tiny budget: it learns, it is reproducible, seeds and hyperparameters vmap, CAPS
smooths the policy, and a saved policy evaluates as before."""

import jax
import jax.numpy as jnp
import numpy as np

from model_free_checks import (check_api_boundaries_fail_clearly, check_deterministic_and_bounded,
                               check_frozen_learning_rate, check_improves,
                               check_same_key_same_result,
                               check_saved_policy_evaluates_identically, final, models,
                               module_fixtures)
from x8jax import AttitudeEnv, fixed_target, make_params, targets_rad
from x8jax.agents import sac
from x8jax.agents.common import run_training
from x8jax.params import DEG

# A short no-wind task: 4 s episodes, targets of the easy class, 10k steps per model.
EASY = jnp.array([30.0, 20.0]) * DEG
TASK = make_params("nominal", max_steps=400, target_low=-EASY, target_high=EASY)
CONFIG = sac.SACConfig.preset("paper", hidden=(64, 64), batch_size=128, learning_starts=2000,
                              total_timesteps=10_000, buffer_size=10_000,
                              steps_per_iteration=500, eval_every=4, eval_steps=400,
                              eval_targets=2)
# Models trained together: two seeds plain, the same two with CAPS (strong: the plain policy is
# still smooth at this budget), the first with policy learning rate 0.
KEYS, HYPERS = models(CONFIG, (1, 2164), caps=1000.0, frozen_lr="policy_lr")


trainer, trained, together = module_fixtures(lambda: sac.make_trainer(CONFIG, TASK), KEYS,
                                             HYPERS)


def test_training_improves_on_the_untrained_policy(together):
    check_improves(together, 0.8)


def test_policy_learning_rate_is_swept_per_model(together):
    check_frozen_learning_rate(together, moved_by=0.1)


def observations_along(params, target, steps=400):
    """Observations of one deterministic episode flying ``target``."""
    env, env_params = AttitudeEnv(), fixed_target(TASK, target)
    obs, state = env.reset(jax.random.PRNGKey(0), env_params)

    def step(carry, key):
        obs, state = carry
        action, _ = sac.POLICY.act(params, (), obs, key)
        next_obs, state, *_ = env.step_env(key, state, action, env_params)
        return (next_obs, state), obs
    return jax.lax.scan(step, (obs, state), jax.random.split(jax.random.PRNGKey(1), steps))[1]


def test_caps_lowers_the_actuation_fluctuation(together):
    """The evaluation's surface fluctuation, and CAPS's own target: the change of the
    deterministic action between consecutive states, on one state sequence (flown by the
    plain seed-1 policy) and on the replayed batches."""
    fluct = final(together, "eval_fluct")
    assert np.all(fluct[2:4] < fluct[0:2]), fluct
    params = together["policy_params"]
    obs = jnp.concatenate([observations_along(jax.tree.map(lambda x: x[0], params), t)
                           for t in jnp.asarray(targets_rad("easy")[:3])])
    actions = jax.vmap(lambda p: sac.deterministic_action(p, obs))(params)
    fluctuation = np.asarray(jnp.abs(jnp.diff(actions, axis=1)).mean(axis=(1, 2)))
    assert np.all(fluctuation[2:4] < fluctuation[0:2]), fluctuation
    assert np.all(final(together, "caps_loss")[2:4] < 0.1 * final(together, "caps_loss")[0:2])


def test_same_key_same_result(trained):
    check_same_key_same_result(trained[0], KEYS, HYPERS, trained[1])


def test_a_seed_trained_alone_matches_it_trained_with_others(trainer, together):
    """Host loop with one model against the vmapped single program: equal up to the float
    rounding of two compilations, which SAC amplifies fast; so the first iterations agree."""
    alone, timing = run_training(trainer, KEYS[:1], jax.tree.map(lambda x: x[:1], HYPERS),
                                 progress=None, chunk=3)
    assert timing["env_steps_per_model"] == 10_000
    for name in ("q_loss", "q_mean", "alpha", "reward_scale"):
        np.testing.assert_allclose(np.asarray(alone["metrics"][name])[0, :2],
                                   together["metrics"][name][0, :2], rtol=1e-3)


def test_policy_is_deterministic_and_bounded(together):
    check_deterministic_and_bounded(sac.POLICY, together)


def test_api_boundaries_fail_clearly(trainer, together):
    check_api_boundaries_fail_clearly(trainer, together)


def test_saved_policy_evaluates_identically(together, tmp_path):
    check_saved_policy_evaluates_identically("sac", sac.POLICY, CONFIG, together, TASK, tmp_path)
