"""PPO with memory (ours): the history buffer and the GRU reset at episode starts, the GRU's
training pass re-runs exactly what acting computed, a GRU seed depends on nothing trained beside
it, and the memory policies save, load and fly."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from model_free_checks import check_saved_policy_evaluates_identically
from x8jax import make_params
from x8jax.agents import ppo, registry
from x8jax.agents.host_loop import run_training
from x8jax.agents.memory import gru_sequence, init_gru, push_history
from x8jax.agents.networks import normal_log_prob
from x8jax.task.env import AttitudeEnv

# Episodes of 40 steps, so every 64-step rollout crosses episode starts.
TASK = make_params("nominal", max_steps=40)
SMALL = {"num_envs": 4, "num_steps": 64, "total_timesteps": 4 * 64 * 6, "num_minibatches": 4,
         "update_epochs": 2, "eval_every": 3, "eval_targets": 1, "eval_steps": 100,
         "sequence_length": 16, "learning_rate": 1e-3}
GRU = ppo.PPOConfig.preset("paper", memory="gru", **SMALL)
HISTORY = ppo.PPOConfig.preset("paper", memory="history", history_length=3, **SMALL)
KEYS = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2164)])


def first_state(config, key=KEYS[0]):
    trainer = ppo.make_trainer(config, TASK)
    return jax.jit(trainer.init)(key, config.hyper)[0]


def test_history_fills_at_a_start_and_shifts_otherwise():
    buffer = jnp.arange(6.0).reshape(3, 2)
    obs = jnp.array([10.0, 11.0])
    np.testing.assert_array_equal(push_history(buffer, obs, False),
                                  [[2.0, 3.0], [4.0, 5.0], [10.0, 11.0]])
    np.testing.assert_array_equal(push_history(buffer, obs, True), [[10.0, 11.0]] * 3)
    batch = push_history(jnp.stack([buffer, buffer]), jnp.stack([obs, obs]),
                         jnp.array([True, False]))
    np.testing.assert_array_equal(batch[0], [[10.0, 11.0]] * 3)
    np.testing.assert_array_equal(batch[1, -1], obs)


def test_gru_state_is_zeroed_where_an_episode_starts():
    params = init_gru(jax.random.PRNGKey(0), 14, 8, 5)
    obs = jax.random.normal(jax.random.PRNGKey(1), (10, 14))
    start = jnp.zeros(10, bool).at[6].set(True)
    states = gru_sequence(params, jnp.ones(5), obs, start)
    fresh = gru_sequence(params, jnp.zeros(5), obs[6:], jnp.zeros(4, bool))
    np.testing.assert_allclose(states[6:], fresh, rtol=1e-6)
    unreset = gru_sequence(params, jnp.ones(5), obs, jnp.zeros(10, bool))
    assert not np.allclose(unreset[6:], fresh, atol=1e-3)  # the reset is what made them equal


@pytest.mark.slow  # compiles a memory PPO (ours, opt-in); its units stay fast
def test_rollout_marks_starts_and_the_history_holds_its_episode_only():
    state = first_state(HISTORY)
    _, traj = jax.jit(lambda s: ppo.rollout(AttitudeEnv(), TASK, HISTORY, s,
                                            jax.random.PRNGKey(3)))(state)
    starts = np.concatenate([np.ones((1, 4), bool), np.asarray(traj["done"][:-1])])
    assert starts[1:].any()  # episodes ended inside the rollout
    stacked = np.asarray(traj["obs"]).reshape(64, 4, 3, 14)
    for t in range(1, 64):
        for n in range(4):
            if starts[t, n]:
                assert np.all(stacked[t, n] == stacked[t, n, -1])
            else:
                np.testing.assert_array_equal(stacked[t, n, :-1], stacked[t - 1, n, 1:])


@pytest.mark.slow  # compiles a memory PPO (ours, opt-in); its units stay fast
def test_gru_training_pass_recomputes_what_acting_computed():
    """On the rollout's own parameters the sequences re-run from their stored states give the
    rollout's log-probabilities and values (ratio 1), across episode starts inside them."""
    state = first_state(GRU)

    @jax.jit
    def rollout_and_training_pass(state):  # one program: eagerly, each operation compiles alone
        (_, obs, _, _, memory, start), traj = ppo.rollout(AttitudeEnv(), TASK, GRU, state,
                                                          jax.random.PRNGKey(3))
        last = ppo.read_memory(GRU, state.params, memory, obs, start)[2]
        batch = ppo.sequence_batch(state.params, traj, last, GRU.hyper, GRU.sequence_length)
        mean, log_std, values, _ = ppo.recurrent(state.params, batch)
        _, info = ppo.ppo_loss(state.params, batch, GRU.hyper, ppo.recurrent)
        return traj, batch, normal_log_prob(batch["action"], mean, log_std), values, info

    traj, batch, log_prob, values, info = rollout_and_training_pass(state)
    assert np.asarray(traj["start"])[1:].any()
    np.testing.assert_array_equal(np.asarray(traj["start"])[1:], np.asarray(traj["done"])[:-1])
    assert batch["obs"].shape == (16, 16, 14) and batch["memory_in"][0].shape == (16, 64)
    np.testing.assert_allclose(log_prob, batch["log_prob"], atol=2e-5)
    np.testing.assert_allclose(values, batch["value"], atol=2e-5)
    assert abs(float(info["approx_kl"])) < 1e-6


@pytest.mark.slow  # trains the GRU PPO twice
def test_a_gru_seed_depends_on_nothing_trained_beside_it():
    """The history's buffers are per environment like the observations (the rollout test), so
    the MLP's partner test covers it; the GRU adds the stored states and sequences. Seed 1
    trained beside seed 2164 and beside another seed, in other chunks, ends with the same bits;
    the partner itself changes."""
    trainer = ppo.make_trainer(GRU, TASK)
    together, _ = run_training(trainer, KEYS, progress=None, chunk=4)
    other_keys = KEYS.at[1].set(jax.random.PRNGKey(7))
    beside_another, _ = run_training(trainer, other_keys, progress=None, chunk=6)
    first = lambda tree: jax.tree.map(lambda x: x[0], tree)
    chex.assert_trees_all_equal(first(together), first(beside_another), strict=True)
    assert not np.allclose(together["metrics"]["v_loss"][1], beside_another["metrics"]["v_loss"][1])
    assert not np.allclose(together["metrics"]["v_loss"][0], together["metrics"]["v_loss"][1])


def test_memory_variants_are_registered_beside_the_papers():
    ppo_algorithm = registry.get("ppo")
    assert ppo_algorithm.paper_table_variants == ("base", "caps", "avp")
    config = ppo_algorithm.config("tiny", "gru-caps")
    assert config.memory == "gru" and float(config.hyper.caps_lambda) == registry.CAPS_WEIGHT
    assert ppo_algorithm.variants["hist-avp"].reward_clips == ppo.AVP_CLIPS
    assert ppo_algorithm.policy(config) is ppo.policy_for(config)


def test_every_variant_is_valid_at_every_preset():
    ppo_algorithm = registry.get("ppo")
    for preset in ppo.PPOConfig.PRESETS:
        for variant in ppo_algorithm.variants:
            ppo_algorithm.config(preset, variant).validate()


def test_memory_settings_are_checked():
    with pytest.raises(ValueError, match="unknown memory 'lstm'"):
        ppo.PPOConfig.preset("tiny", memory="lstm")
    with pytest.raises(ValueError, match="multiple of sequence_length = 100"):
        ppo.PPOConfig.preset("tiny", memory="gru", sequence_length=100)


@pytest.mark.slow  # compiles a memory PPO (ours, opt-in); its units stay fast
def test_gru_policy_saves_loads_and_flies_from_a_zero_state(tmp_path):
    params = jax.jit(jax.vmap(lambda k: ppo.actor_params(GRU, ppo.init_params(k, GRU))))(KEYS)
    policy = ppo.policy_for(GRU)
    np.testing.assert_array_equal(policy.init(None), np.zeros(GRU.gru_size))
    one = jax.tree.map(lambda x: x[0], params)
    obs = jnp.linspace(-1.0, 1.0, 14)
    action, hidden = policy.act(one, policy.init(None), obs, None)
    again, _ = policy.act(one, hidden, obs, None)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
    assert not np.allclose(hidden, 0.0) and not np.array_equal(action, again)  # it remembers
    check_saved_policy_evaluates_identically("ppo", policy, GRU, {"policy_params": params}, TASK,
                                             tmp_path)
