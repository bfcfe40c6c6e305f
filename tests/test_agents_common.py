"""The pieces PPO and SAC share: reward normalisation, replay, networks, configs, helpers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax.agents import ppo, sac
from x8jax.agents.networks import init_mlp, mlp, orthogonal_kernel
from x8jax.agents.normalization import RewardNormalizer
from x8jax.agents.replay import ReplayBuffer
from x8jax.agents.trainer import EpisodeStats, broadcast_hyper, maybe_evaluate, stack_trees


def gymnasium_normalize_reference(rewards, terminated, gamma, eps=1e-8):
    """gymnasium's NormalizeReward, one wrapper per environment, in float64 numpy."""
    steps, envs = rewards.shape
    out = np.zeros_like(rewards)
    for e in range(envs):
        ret, mean, var, count = 0.0, 0.0, 1.0, 1e-4
        for t in range(steps):
            ret = ret * gamma * (1 - terminated[t, e]) + rewards[t, e]
            delta, total = ret - mean, count + 1
            mean, var = mean + delta / total, (var * count + delta**2 * count / total) / total
            count = total
            out[t, e] = rewards[t, e] / np.sqrt(var + eps)
    return out


@pytest.mark.parametrize("reset_on_truncation", [False, True])
def test_reward_normalizer_matches_gymnasium(reset_on_truncation):
    rng = np.random.default_rng(0)
    rewards = -rng.uniform(0, 1, (60, 3))
    terminated = np.zeros((60, 3), bool)
    terminated[20, 1] = True
    truncated = np.zeros((60, 3), bool)
    truncated[35, :] = True
    reset = terminated | truncated if reset_on_truncation else terminated
    expected = gymnasium_normalize_reference(rewards, reset.astype(float), 0.99)

    def step(norm, x):
        return norm.normalize(x[0], x[1], 0.99)
    _, got = jax.lax.scan(step, RewardNormalizer.create(3),
                          (jnp.asarray(rewards, jnp.float32), jnp.asarray(reset)))
    np.testing.assert_allclose(np.asarray(got), expected, rtol=2e-5)
    if not reset_on_truncation:  # the truncation at step 35 must then change nothing
        alt = gymnasium_normalize_reference(rewards, (terminated | truncated).astype(float), 0.99)
        assert not np.allclose(alt, expected)


def stream(values):
    return {"x": jnp.asarray(values, jnp.float32), "flag": jnp.asarray(values) % 2 == 0}


def sampled_values(batch):
    return set(np.asarray(batch["x"]).astype(int).tolist())


def test_replay_ring_keeps_the_most_recent():
    buffer = ReplayBuffer.create({"x": jnp.zeros(()), "flag": jnp.asarray(False)}, capacity=5)
    buffer = buffer.add(stream([0, 1, 2])).add(stream([3, 4, 5, 6]))
    batch = buffer.sample(jax.random.PRNGKey(0), 2000)
    assert sampled_values(batch) == {2, 3, 4, 5, 6}
    np.testing.assert_array_equal(np.asarray(batch["flag"]), np.asarray(batch["x"]) % 2 == 0)


def test_replay_pending_block_samples_as_if_added():
    buffer = ReplayBuffer.create({"x": jnp.zeros(()), "flag": jnp.asarray(False)}, capacity=5)
    buffer = buffer.add(stream([0, 1, 2]))
    pending = buffer.pending(4)
    assert sampled_values(buffer.sample(jax.random.PRNGKey(1), 500, pending)) == {0, 1, 2}
    pending = pending.add(stream([3, 4])).add(stream([5, 6]))
    batch = buffer.sample(jax.random.PRNGKey(2), 5000, pending)
    counts = np.bincount(np.asarray(batch["x"]).astype(int), minlength=7)
    assert set(np.nonzero(counts)[0].tolist()) == {2, 3, 4, 5, 6}
    assert counts[2:].min() > 850  # uniform: 1000 each
    np.testing.assert_array_equal(np.asarray(batch["flag"]), np.asarray(batch["x"]) % 2 == 0)
    flushed = buffer.flush(pending)
    assert sampled_values(flushed.sample(jax.random.PRNGKey(3), 2000)) == {2, 3, 4, 5, 6}
    assert int(flushed.size) == 5 and int(flushed.pointer) == 2


def test_replay_draws_do_not_depend_on_unused_capacity():
    """A buffer that never wraps samples the same transitions whatever its capacity: why SAC
    `fast` may hold exactly its budget (750k) instead of the paper's 1M and train the same bits."""
    def draws(capacity):
        buffer = ReplayBuffer.create({"x": jnp.zeros(()), "flag": jnp.asarray(False)}, capacity)
        buffer = buffer.add(stream([0, 1, 2, 3, 4]))
        pending = buffer.pending(4).add(stream([5, 6, 7, 8]))
        return [np.asarray(buffer.sample(jax.random.PRNGKey(k), 64, pending)["x"])
                for k in range(3)] + [np.asarray(buffer.flush(pending).sample(
                    jax.random.PRNGKey(9), 64)["x"])]
    exact, roomy = draws(9), draws(1000)
    for a, b in zip(exact, roomy):
        np.testing.assert_array_equal(a, b)
    assert len(set(np.concatenate(exact).astype(int).tolist())) == 9  # every transition seen
    wrapped = draws(6)  # a buffer too small to hold them all draws others
    assert any((a != b).any() for a, b in zip(exact, wrapped))


def test_replay_sequences_run_oldest_first_across_the_ring_end_and_mask_after_an_end():
    buffer = ReplayBuffer.create({"x": jnp.zeros(()), "done": jnp.asarray(False)}, capacity=8)
    x = jnp.arange(11.0)  # the ring holds 3..10, 8..10 in slots 0..2
    for part in (slice(0, 6), slice(6, 11)):
        buffer = buffer.add({"x": x[part], "done": x[part] == 5})
    window, mask = buffer.sample_sequences(jax.random.PRNGKey(0), 500, 3)
    first = np.asarray(window["x"][0]).astype(int)
    assert set(first.tolist()) == {3, 4, 5, 6, 7, 8}  # every window that fits, no other
    np.testing.assert_array_equal(np.asarray(window["x"]), first[None] + np.arange(3)[:, None])
    expected = np.ones((3, 500), bool)
    expected[2, first == 4] = False  # 4, 5 | 6: the episode ended at 5
    expected[1:, first == 5] = False  # 5 | 6, 7
    np.testing.assert_array_equal(np.asarray(mask), expected)
    with pytest.raises(ValueError, match="'done'"):
        ReplayBuffer.create({"x": jnp.zeros(())}, 4).sample_sequences(jax.random.PRNGKey(0),
                                                                       2, 2)


def test_replay_rejects_empty_capacity():
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer.create({"x": jnp.zeros(())}, capacity=0)


@pytest.mark.parametrize("shape", [(14, 64), (64, 64), (64, 2)])
def test_orthogonal_kernel_is_orthogonal(shape):
    k = orthogonal_kernel(jax.random.PRNGKey(0), *shape, gain=2.0, dtype=jnp.float32)
    gram = k @ k.T if shape[0] < shape[1] else k.T @ k
    np.testing.assert_allclose(np.asarray(gram), 4.0 * np.eye(min(shape)), atol=1e-5)


def test_mlp_shapes_and_init_choices():
    params = init_mlp(jax.random.PRNGKey(0), (14, 32, 3), "torch")
    assert mlp(params, jnp.ones((5, 14)), "relu").shape == (5, 3)
    bound = 1 / np.sqrt(14)
    assert float(jnp.abs(params["dense_0"]["kernel"]).max()) <= bound
    with pytest.raises(ValueError, match="unknown init"):
        init_mlp(jax.random.PRNGKey(0), (3, 3), "xavier")
    with pytest.raises(ValueError, match="gains"):
        init_mlp(jax.random.PRNGKey(0), (3, 4, 3), "orthogonal", gains=(1.0,))


@pytest.mark.parametrize("config_type", [ppo.PPOConfig, sac.SACConfig])
def test_config_presets_and_round_trip(config_type):
    paper = config_type.preset("paper")
    assert paper == config_type()
    quick = config_type.preset("quick", caps_lambda=0.05)
    assert quick.hyper.caps_lambda == 0.05 and quick.total_timesteps < paper.total_timesteps
    assert config_type.from_dict(quick.to_dict()) == quick
    with pytest.raises(ValueError, match="unknown preset 'huge'.*paper"):
        config_type.preset("huge")
    with pytest.raises(ValueError, match="unknown .* settings \\['epochs'\\]"):
        config_type.preset("paper", epochs=3)


def test_a_field_added_later_stays_out_of_the_dict_and_the_config_id_at_its_default():
    import dataclasses
    from x8jax.agents.config import PresetConfig, added_later

    @dataclasses.dataclass(frozen=True)
    class Before(PresetConfig):
        width: int = 4

    @dataclasses.dataclass(frozen=True)
    class After(PresetConfig):
        width: int = 4
        option: float = added_later(0.0)

    assert After().to_dict() == Before().to_dict() == {"width": 4}
    assert After.from_dict(Before().to_dict()) == After()  # an earlier saved config loads
    changed = After().replace(option=0.25)
    assert changed.to_dict() == {"width": 4, "option": 0.25}
    assert After.from_dict(changed.to_dict()) == changed


def test_config_validation_names_the_bad_value():
    with pytest.raises(ValueError, match="num_minibatches = 7"):
        ppo.PPOConfig.preset("paper", num_minibatches=7)
    with pytest.raises(ValueError, match="total_timesteps = 100"):
        ppo.PPOConfig.preset("paper", total_timesteps=100)
    with pytest.raises(ValueError, match="policy_frequency = 3"):
        sac.SACConfig.preset("paper", policy_frequency=3)
    with pytest.raises(ValueError, match="num_envs must be a positive integer, got 0"):
        sac.SACConfig.preset("paper", num_envs=0)


def test_episode_stats_report_finished_episodes():
    stats = EpisodeStats.create(2)
    stats, ret, length = stats.step(jnp.array([-1.0, -2.0]), jnp.array([False, False]))
    stats, ret, length = stats.step(jnp.array([-1.0, -2.0]), jnp.array([True, False]))
    np.testing.assert_allclose(np.asarray(ret), [-2.0, 0.0])
    np.testing.assert_array_equal(np.asarray(length), [2, 0])
    np.testing.assert_allclose(np.asarray(stats.episode_return), [0.0, -4.0])


def test_maybe_evaluate_runs_only_when_due_also_under_vmap():
    evaluate = lambda p: {"eval_rmse": jnp.sum(p)}
    run = jax.vmap(lambda p, i: maybe_evaluate(evaluate, p, i, every=3, last=7),
                   in_axes=(0, None))
    params = jnp.ones((2, 4))
    assert np.all(np.isnan(np.asarray(run(params, 0)["eval_rmse"])))
    np.testing.assert_allclose(np.asarray(run(params, 2)["eval_rmse"]), [4.0, 4.0])
    np.testing.assert_allclose(np.asarray(run(params, 7)["eval_rmse"]), [4.0, 4.0])


def test_hyperparameter_batches():
    batch = stack_trees([ppo.PPOHyper(), ppo.PPOHyper(learning_rate=1e-3)])
    np.testing.assert_allclose(np.asarray(batch.learning_rate), [3e-4, 1e-3])
    assert broadcast_hyper(sac.SACHyper(), 3).q_lr.shape == (3,)
