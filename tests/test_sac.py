"""SAC on a tiny budget: it learns, it is reproducible, seeds and hyperparameters vmap, CAPS
smooths the policy, and a saved policy evaluates as before."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from model_free_checks import (check_api_boundaries_fail_clearly, check_deterministic_and_bounded,
                               check_frozen_learning_rate, check_improves,
                               check_same_bits_beside_other_partners,
                               check_saved_policy_evaluates_identically, final, models,
                               module_fixtures)
from x8jax import AttitudeEnv, fixed_target, make_params, targets_rad
from x8jax.agents import sac
from x8jax.task.obs_transforms import mirror_action, mirror_obs, scale_obs
from x8jax.sim.params import DEG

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


@pytest.mark.slow  # trains the module's program a second time
def test_same_key_same_bits_whatever_is_trained_beside_it(trained):
    check_same_bits_beside_other_partners(trained[0], KEYS, HYPERS, trained[1])


def test_policy_is_deterministic_and_bounded(together):
    check_deterministic_and_bounded(sac.POLICY, together)


def test_api_boundaries_fail_clearly(trainer, together):
    check_api_boundaries_fail_clearly(trainer, together)


def test_saved_policy_evaluates_identically(together, tmp_path):
    check_saved_policy_evaluates_identically("sac", sac.POLICY, CONFIG, together, TASK, tmp_path)


# The settings of parallel training (ours, opt-in): n-step targets, several updates per vector
# step, LayerNorm in the critics.

def test_n_step_transition_sums_rewards_up_to_the_first_episode_end():
    """Three environments' windows of 4 one-step transitions: one without an end, one that
    terminated at its second step, one truncated at its third; against a plain loop."""
    n, envs, gamma = 4, 3, 0.9
    rng = np.random.default_rng(0)
    ended = np.zeros((n, envs), bool)
    terminated = np.zeros((n, envs), bool)
    ended[1, 1] = terminated[1, 1] = True
    ended[2, 2] = True
    ended[3, 0] = True  # the last step may end too: it is inside the window
    normal = lambda *shape: rng.normal(size=shape).astype(np.float32)
    window = {"obs": normal(n, envs, 14), "action": normal(n, envs, 2),
              "reward": normal(n, envs), "next_obs": normal(n, envs, 14),
              "terminated": terminated, "ended": ended}
    out = jax.device_get(sac.n_step_transition(jax.tree.map(jnp.asarray, window), gamma))
    for e in range(envs):
        ret, m = 0.0, 0
        for k in range(n):
            ret += gamma**k * window["reward"][k, e]
            m = k + 1
            if ended[k, e]:
                break
        np.testing.assert_allclose(out["reward"][e], ret, rtol=1e-5)
        np.testing.assert_allclose(out["gamma_n"][e], gamma**m, rtol=1e-5)
        np.testing.assert_array_equal(out["bootstrap_obs"][e], window["next_obs"][m - 1, e])
        assert out["terminated"][e] == terminated[m - 1, e]
        np.testing.assert_array_equal(out["next_obs"][e], window["next_obs"][0, e])
        np.testing.assert_array_equal(out["obs"][e], window["obs"][0, e])


PARALLEL = sac.SACConfig.preset("tiny", num_envs=4, learning_starts=200, n_step=3,
                                updates_per_step=3, critic_layer_norm=True,
                                steps_per_iteration=10, total_timesteps=200 + 4 * 10 * 3)


@pytest.fixture(scope="module")
def parallel_states():
    """A `PARALLEL` trainer's state after init's random steps, and after one iteration."""
    trainer = sac.make_trainer(PARALLEL, TASK)
    initial, _ = jax.jit(trainer.init)(jax.random.PRNGKey(3), PARALLEL.hyper)
    after, metrics = jax.jit(trainer.update)(initial, jnp.asarray(0, jnp.int32))
    return jax.device_get((initial, after, metrics))


@pytest.mark.slow  # a second SAC trainer, of the parallel settings (ours)
def test_n_step_buffer_holds_each_step_once_with_its_window(parallel_states):
    """After init's random steps: the buffer's transitions of one environment follow each other
    (one's next observation is the next one's observation), and each bootstraps from the
    observation ``n_step`` steps later, with ``gamma^n_step``."""
    s = parallel_states[0]
    held = int(s.buffer.size)
    assert held == (PARALLEL.random_steps - (PARALLEL.n_step - 1)) * PARALLEL.num_envs
    data = jax.tree.map(lambda x: np.asarray(x[:held]).reshape(
        (-1, PARALLEL.num_envs) + x.shape[1:]), s.buffer.data)
    assert not data["ended"].any()  # 50 random steps: no episode ends in a 400-step task
    np.testing.assert_array_equal(data["next_obs"][:-1], data["obs"][1:])
    n = PARALLEL.n_step
    np.testing.assert_array_equal(data["bootstrap_obs"][:-n], data["obs"][n:])
    np.testing.assert_allclose(data["gamma_n"], PARALLEL.hyper.gamma ** n, rtol=1e-6)


@pytest.mark.slow  # a second SAC trainer, of the parallel settings (ours)
def test_updates_per_step_sets_the_number_of_gradient_steps(parallel_states):
    """Adam's step counts after one iteration: ``updates_per_step`` Q steps per vector step,
    and policy steps on every ``policy_frequency``-th update (that many each)."""
    _, s, metrics = parallel_states
    counts = {name: int(jax.tree.leaves(
        s.opt_states[name], is_leaf=lambda x: isinstance(x, optax.ScaleByAdamState))[0].count)
        for name in ("q", "actor")}
    updates = PARALLEL.steps_per_iteration * PARALLEL.updates_per_step
    assert counts == {"q": updates, "actor": updates // PARALLEL.policy_frequency
                      * PARALLEL.policy_frequency}, counts
    assert np.isfinite(metrics["q_loss"]) and np.isfinite(metrics["actor_loss"])


@pytest.mark.slow  # compiles two SAC first steps (ours, opt-in)
def test_obs_scaling_stores_scaled_observations_and_flies_them():
    """With ``obs_scaling`` one uniform random step, in 1-step episodes (so the stored next
    observation is the finished episode's last one), stores `scale_obs` of what it stores
    without, and the agent carries on from the scaled fresh episode; the evaluation policy
    scales the env's observation."""
    task, keys = make_params("nominal", max_steps=1), jax.random.split(jax.random.PRNGKey(3), 4)
    stepped = {}
    for scaling in (False, True):
        config = dataclasses.replace(PARALLEL, n_step=1, obs_scaling=scaling)

        def first_step(keys):  # one program: eager, the initial state compiles op by op
            start = sac.initial_state(config, AttitudeEnv(), task, config.hyper, *keys[:3])
            return sac.env_step(AttitudeEnv(), task, config, start, keys[3], uniform=True)[:2]
        stepped[scaling] = jax.jit(first_step)(keys)
    (raw, raw_stored), (scaled, stored) = stepped[False], stepped[True]
    assert bool(raw_stored["ended"].all())
    for name in ("obs", "next_obs"):
        np.testing.assert_allclose(stored[name], scale_obs(raw_stored[name]), rtol=1e-6,
                                   atol=1e-6)
    np.testing.assert_allclose(scaled.obs, scale_obs(raw.obs), rtol=1e-6, atol=1e-6)
    assert np.abs(stored["next_obs"][:, 2]).max() < 1.0  # the airspeed, ~60 km/h raw
    obs, actor = raw_stored["obs"], scaled.params["actor"]
    np.testing.assert_array_equal(sac.policy_for(config).act(actor, (), obs, None)[0],
                                  sac.POLICY.act(actor, (), scale_obs(obs), None)[0])
    assert sac.policy_for(PARALLEL) is sac.POLICY
    with pytest.raises(ValueError, match=r"end in 14 values \(phi, .*got shape \(4, 13\)"):
        sac.policy_for(config).act(actor, (), obs[:, :13], None)


def test_critic_layer_norm_makes_the_q_heads_scale_invariant():
    """With LayerNorm each hidden layer forgets the scale of its input: scaling the first
    layer's weights and biases by 10 leaves the Qs unchanged; without it they change."""
    params = sac.init_params(jax.random.PRNGKey(0), PARALLEL)["q"]
    scaled = {**params, "dense_0": jax.tree.map(lambda x: 10.0 * x, params["dense_0"])}
    obs = jax.random.normal(jax.random.PRNGKey(1), (8, 14))
    action = jax.random.uniform(jax.random.PRNGKey(2), (8, 2), minval=-1.0, maxval=1.0)
    np.testing.assert_allclose(sac.q_values(scaled, obs, action, True),
                               sac.q_values(params, obs, action, True), rtol=1e-4, atol=1e-5)
    assert not np.allclose(sac.q_values(scaled, obs, action), sac.q_values(params, obs, action))


def test_mirror_half_mirrors_the_second_half_of_every_observation_and_action():
    """`mirror_half` replaces the batch's second half by its mirror images: observations (the
    one-step next and the n-step bootstrap ones too) and actions mirrored, rewards and flags
    kept, the first half untouched."""
    rng = np.random.default_rng(0)
    batch = {name: jnp.asarray(rng.normal(size=(6,) + shape).astype(np.float32))
             for name, shape in (("obs", (14,)), ("next_obs", (14,)), ("bootstrap_obs", (14,)),
                                 ("action", (2,)), ("reward", ()), ("gamma_n", ()))}
    batch.update(terminated=jnp.asarray(rng.random(6) < 0.5), ended=jnp.ones(6, bool))
    out = sac.mirror_half(batch)
    assert set(out) == set(batch)
    mirrors = {"obs": mirror_obs, "next_obs": mirror_obs, "bootstrap_obs": mirror_obs,
               "action": mirror_action}
    for name, value in batch.items():
        np.testing.assert_array_equal(out[name][:3], value[:3])
        np.testing.assert_array_equal(out[name][3:], mirrors.get(name, lambda x: x)(value[3:]))


@pytest.mark.slow  # a second SAC trainer, of the parallel settings (ours)
def test_mirror_augment_changes_the_updates_not_the_data(parallel_states):
    """``mirror_augment`` acts on the sampled batches only: from the same key the buffer holds
    the same random steps and the same first vector step of the iteration (acted before any
    update), and the networks end elsewhere after the iteration's updates."""
    config = dataclasses.replace(PARALLEL, mirror_augment=True)
    trainer = sac.make_trainer(config, TASK)
    initial, _ = jax.jit(trainer.init)(jax.random.PRNGKey(3), config.hyper)
    after = jax.device_get(jax.jit(trainer.update)(initial, jnp.asarray(0, jnp.int32))[0])
    _, plain, _ = parallel_states
    before_updates = int(parallel_states[0].buffer.size) + PARALLEL.num_envs
    for name in ("obs", "action", "reward", "bootstrap_obs"):
        np.testing.assert_array_equal(after.buffer.data[name][:before_updates],
                                      plain.buffer.data[name][:before_updates])
    for name in ("actor", "q"):
        assert not np.allclose(after.params[name]["dense_0"]["kernel"],
                               plain.params[name]["dense_0"]["kernel"]), name


def test_parallel_settings_are_checked():
    for bad, named in (({"n_step": 0}, "n_step"), ({"updates_per_step": 0}, "updates_per_step"),
                       ({"num_envs": 4, "learning_starts": 8, "n_step": 3}, "n_step = 3"),
                       ({"mirror_augment": True, "batch_size": 31},
                        "batch_size = 31 must be even")):
        with pytest.raises(ValueError, match=named):
            sac.SACConfig.preset("tiny", **bad)
