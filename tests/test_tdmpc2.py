"""TD-MPC2 (tiny preset): model pieces, the planner on a known reward, and training behaviour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import AttitudeEnv, make_params
from x8jax.agents import registry, tdmpc2
from x8jax.agents.common import run_training
from x8jax.agents.tdmpc2 import world_model as wm
from x8jax.agents.tdmpc2.planner import initial_mean, plan
from x8jax.agents.tdmpc2.train import empty_replay, sample_batch
from x8jax.env import ACTION_SIZE, OBS_SIZE

TINY = tdmpc2.TDMPC2Config.preset("tiny")
ALGORITHM = registry.get("tdmpc2")


def test_simnorm_groups_are_distributions():
    x = 3.0 * jax.random.normal(jax.random.PRNGKey(0), (5, 32))
    groups = wm.simnorm(x, 8).reshape(5, 4, 8)
    np.testing.assert_allclose(groups.sum(-1), 1.0, rtol=1e-6)
    assert bool(jnp.all(groups > 0))
    # Each group is the softmax of its own entries only.
    np.testing.assert_allclose(groups[:, 1], jax.nn.softmax(x.reshape(5, 4, 8)[:, 1]), rtol=1e-6)


def test_mish_equals_x_tanh_softplus_and_its_gradient():
    x = jnp.concatenate([jnp.linspace(-30.0, 30.0, 601), jnp.array([-1e4, 1e4])])
    np.testing.assert_allclose(wm.mish(x), x * jnp.tanh(jax.nn.softplus(x)), rtol=2e-6,
                               atol=1e-7)
    grad = jax.vmap(jax.grad(wm.mish))(x)
    np.testing.assert_allclose(grad, jax.vmap(jax.grad(jax.nn.mish))(x), rtol=1e-5, atol=1e-6)


def test_two_random_heads_are_distinct_heads_of_the_ensemble():
    heads = {"w": jnp.arange(5.0)}
    for seed in range(10):
        chosen = wm.two_random_heads(heads, jax.random.PRNGKey(seed))["w"]
        assert chosen.shape == (2,) and chosen[0] != chosen[1]
    drawn = {float(v) for seed in range(40)
             for v in wm.two_random_heads(heads, jax.random.PRNGKey(seed))["w"]}
    assert drawn == {0.0, 1.0, 2.0, 3.0, 4.0}
    pair = {"w": jnp.array([7.0, 8.0])}
    np.testing.assert_array_equal(wm.two_random_heads(pair, jax.random.PRNGKey(0))["w"],
                                  pair["w"])


def test_encoder_and_dynamics_end_in_simnorm():
    params = wm.init_params(TINY, jax.random.PRNGKey(1), OBS_SIZE, ACTION_SIZE)
    obs = jax.random.normal(jax.random.PRNGKey(2), (3, OBS_SIZE)) * 10
    z = wm.encode(TINY, params, obs)
    z_next = wm.next_latent(TINY, params, z, jnp.ones((3, ACTION_SIZE)))
    for latent in (z, z_next):
        np.testing.assert_allclose(latent.reshape(3, -1, TINY.simnorm_dim).sum(-1), 1.0,
                                   rtol=1e-5)


def test_two_hot_round_trips_and_is_a_distribution():
    config = tdmpc2.TDMPC2Config.preset("paper")
    x = jnp.array([-150.0, -37.2, -1.0, -0.31, 0.0, 0.002, 0.7, 5.5, 900.0])
    encoded = wm.two_hot(config, x)
    np.testing.assert_allclose(encoded.sum(-1), 1.0, rtol=1e-6)
    assert bool(jnp.all(encoded >= 0)) and int((encoded > 0).sum(-1).max()) <= 2
    decoded = wm.symexp(jnp.sum(encoded * wm.bin_centres(config), axis=-1))
    np.testing.assert_allclose(decoded, x, rtol=1e-4, atol=1e-5)
    # Beyond the support [-10, 10] in symlog space the value is clipped.
    big = wm.symexp(jnp.sum(wm.two_hot(config, jnp.array(1e6)) * wm.bin_centres(config)))
    np.testing.assert_allclose(big, wm.symexp(10.0), rtol=1e-4)
    # Logits that are the log of the encoding predict the value back.
    np.testing.assert_allclose(wm.two_hot_inv(config, jnp.log(encoded + 1e-30)), x, rtol=1e-3,
                               atol=1e-4)


def test_minimising_the_soft_cross_entropy_predicts_the_target():
    grad = jax.jit(jax.grad(lambda logits: wm.soft_cross_entropy(TINY, logits, -1.3)))
    logits = jnp.zeros(TINY.num_bins)
    for _ in range(300):
        logits = logits - 2.0 * grad(logits)
    np.testing.assert_allclose(wm.two_hot_inv(TINY, logits), -1.3, rtol=0.02)


def test_policy_prior_log_prob_is_finite_where_tanh_saturates():
    params = wm.init_params(TINY, jax.random.PRNGKey(3), OBS_SIZE, ACTION_SIZE)
    last = params["policy"]["out"]
    params["policy"]["out"] = {**last, "b": jnp.array([40.0, -40.0, 3.0, 3.0])}
    z = wm.encode(TINY, params, jnp.zeros((4, OBS_SIZE)))
    sample = wm.policy_prior(TINY, params["policy"], z, jax.random.PRNGKey(4))
    assert bool(jnp.all(jnp.isfinite(sample.log_prob)))
    np.testing.assert_allclose(jnp.abs(sample.mean_action), 1.0)


def fixed_model(best_action):
    """A hand-made model: latent = observation, still dynamics, reward -|a - best|^2, no value."""
    best = jnp.asarray(best_action)
    return wm.ModelFunctions(
        encode=lambda p, obs: obs,
        next=lambda p, z, a: z,
        reward=lambda p, z, a: -jnp.sum(jnp.square(a - best), axis=-1),
        prior_action=lambda p, z, key: jax.random.uniform(key, z.shape[:-1] + (2,), z.dtype,
                                                          -1.0, 1.0),
        value=lambda p, z, a, key: jnp.zeros(z.shape[:-1], z.dtype))


def test_planner_finds_the_maximiser_of_a_known_reward():
    config = TINY.replace(num_samples=256, num_elites=32, num_pi_trajs=8, iterations=6)
    best = jnp.array([0.35, -0.6])
    act = jax.jit(lambda key: plan(config, fixed_model(best), None, jnp.zeros(4),
                                   initial_mean(config), key, explore=False))
    for seed in range(3):
        action, mean = act(jax.random.PRNGKey(seed))
        np.testing.assert_allclose(action, best, atol=0.06)
        np.testing.assert_allclose(mean, jnp.broadcast_to(best, mean.shape), atol=0.03)


def test_planner_explores_in_training_only_and_stays_in_bounds():
    config = TINY
    model = fixed_model(jnp.array([0.99, -0.99]))
    args = (None, jnp.zeros(4), initial_mean(config), jax.random.PRNGKey(5))
    quiet = plan(config, model, *args, explore=False)[0]
    noisy = plan(config, model, *args, explore=True)[0]
    assert not np.allclose(quiet, noisy)
    assert bool(jnp.all(jnp.abs(noisy) <= 1.0))


def test_planner_warm_starts_from_the_shifted_mean():
    """One iteration on a flat reward with all samples elite leaves the mean near the warm start."""
    config = TINY.replace(num_samples=4096, num_elites=4096, num_pi_trajs=0, iterations=1,
                          temperature=0.0, max_std=0.05)
    flat = fixed_model(jnp.zeros(2))._replace(reward=lambda p, z, a: jnp.zeros(a.shape[:-1]))
    previous = jnp.array([[9.0, 9.0], [0.5, -0.2], [0.1, 0.3]])
    _, mean = plan(config, flat, None, jnp.zeros(4), previous, jax.random.PRNGKey(6), False)
    np.testing.assert_allclose(mean, [[0.5, -0.2], [0.1, 0.3], [0.0, 0.0]], atol=0.01)


def test_replayed_batch_starts_at_o0_then_holds_the_true_next_observations():
    config = TINY.replace(buffer_size=8, batch_size=256)
    i = jnp.arange(11.0)  # the ring wraps: it holds transitions 3..10
    transitions = {"obs": jnp.repeat(i[:, None], OBS_SIZE, 1), "action": jnp.zeros((11, 2)),
                   "reward": i, "next_obs": jnp.repeat(i[:, None] + 0.5, OBS_SIZE, 1),
                   "done": i == 5}
    buffer = empty_replay(config, jnp.float32)
    buffer = buffer.add(jax.tree.map(lambda x: x[:6], transitions))
    buffer = buffer.add(jax.tree.map(lambda x: x[6:], transitions))
    batch = sample_batch(buffer, jax.random.PRNGKey(0), config)
    first = batch.obs[0, :, 0]
    assert batch.obs.shape == (config.horizon + 1, 256, OBS_SIZE)
    assert float(first.min()) >= 3 and float(first.max()) <= 8
    np.testing.assert_allclose(batch.reward, first[None] + jnp.arange(3)[:, None])
    np.testing.assert_allclose(batch.obs[1:, :, 0], batch.reward + 0.5)
    starts_at_4 = first == 4  # crosses the episode end at 5: its step 2 is masked
    assert bool(starts_at_4.any())
    np.testing.assert_array_equal(batch.mask[:, starts_at_4].T,
                                  np.tile([1.0, 1.0, 0.0], (int(starts_at_4.sum()), 1)))


def test_presets_round_trip_and_the_registry_applies_variants():
    assert tdmpc2.TDMPC2Config.preset("paper") == tdmpc2.TDMPC2Config()
    quick = tdmpc2.TDMPC2Config.preset("quick", caps_coef=0.05)
    assert tdmpc2.TDMPC2Config.from_dict(quick.to_dict()) == quick
    assert ALGORITHM.config("quick", "caps") == quick
    assert ALGORITHM.config("tiny", total_steps=600) == TINY.replace(total_steps=600)
    for name in tdmpc2.TDMPC2Config.PRESETS:
        config = tdmpc2.TDMPC2Config.preset(name)
        assert config.env_steps_after(config.num_iterations) == config.total_steps


def test_bad_settings_are_rejected_with_the_allowed_values():
    with pytest.raises(ValueError, match="preset 'huge'"):
        ALGORITHM.config("huge")
    with pytest.raises(ValueError, match="variant 'fancy'"):
        ALGORITHM.config("tiny", "fancy")
    with pytest.raises(ValueError, match="unknown TDMPC2Config settings \\['latent'\\]"):
        ALGORITHM.config("tiny", latent=3)
    with pytest.raises(ValueError, match="num_elites"):
        ALGORITHM.config("tiny", num_elites=1000)
    with pytest.raises(ValueError, match="steps_per_iteration = 300 must divide seed_steps = "
                                         "500 and total_steps = 2000"):
        tdmpc2.TDMPC2Config.preset("tiny", steps_per_iteration=300)


def test_variants_change_what_they_should():
    params = make_params("nominal")
    assert ALGORITHM.config("tiny", "caps").caps_coef == 0.05
    np.testing.assert_allclose(ALGORITHM.train_params("avp", params).reward_clips,
                               [0.25, 0.25, 0.5])
    assert ALGORITHM.train_params("caps", params) is params


# ---------------------------------------------------------------- training (one shared budget)

# Seed steps, the burst and a few planned steps, in iterations of 5: 100 + 100 + 1.
TRAIN_CONFIG = TINY.replace(total_steps=505, seed_steps=500, buffer_size=4000)
BURST = range(100, 200)


class Interrupted(Exception):
    pass


@pytest.fixture(scope="module")
def env_params():
    return make_params("nominal", max_steps=200)  # episodes end inside the budget


@pytest.fixture(scope="module")
def trainer(env_params):
    """One trainer for every training test, so its programs compile once."""
    return tdmpc2.make_trainer(TRAIN_CONFIG, env_params)


@pytest.fixture(scope="module")
def keys():
    return jax.random.split(jax.random.PRNGKey(42), 3)


@pytest.fixture(scope="module")
def seeds_trained_together(trainer, keys):
    """Two seeds vmapped, run by the host loop in chunks of 60 iterations (the last shorter)."""
    lines = []
    result, timing = run_training(trainer, keys[:2], progress=lines.append, print_every_s=0.0,
                                  chunk=60)
    return result, timing, lines


def assert_trees_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_iterations_follow_the_schedule_with_one_metric_structure(trainer,
                                                                  seeds_trained_together):
    result, timing, lines = seeds_trained_together
    assert trainer.num_iterations == 201 and trainer.total_env_steps == 505
    assert [trainer.env_steps_after(i) for i in (0, 100, 150, 200, 201)] == [0, 500, 500, 500,
                                                                            505]
    assert timing["env_steps_per_model"] == 505
    metrics = jax.device_get(result["metrics"])
    losses = np.asarray(metrics["model_loss"])
    flight = np.asarray(metrics["mean_reward"])
    assert losses.shape == flight.shape == (2, 201)
    assert np.all(np.isnan(losses[:, :100])) and np.all(np.isfinite(losses[:, 100:]))
    assert np.all(np.isnan(flight[:, BURST])) and np.all(np.isfinite(flight[:, :100]))
    assert np.all(np.isfinite(flight[:, 200]))
    # The random flights' 200-step episodes end in iterations 39 and 79, and only there.
    returns = np.asarray(metrics["episode_return"])
    assert np.array_equal(np.nonzero(np.isfinite(returns[0]))[0], [39, 79])
    np.testing.assert_array_equal(np.asarray(metrics["episode_length"])[:, [39, 79]], 200)
    assert np.all(returns[:, [39, 79]] < 0)
    # Progress lines run through the burst: it steps no environment.
    assert [line.split(",")[0] for line in lines] == [
        f"train: iteration {i}/201" for i in (60, 120, 180, 201)]
    assert "updates only" in lines[2] and "iterations/s" in lines[2]
    assert "env-steps/s" in lines[1] and "env-steps/s" in lines[3]
    assert "first call (compiled, not timed)" in lines[0]


def test_same_key_and_other_chunks_give_the_same_bits(trainer, seeds_trained_together, keys):
    again, _ = run_training(trainer, keys[:2], progress=None, chunk=37)
    assert_trees_equal(seeds_trained_together[0], again)
    flights = np.asarray(again["metrics"]["mean_reward"])[:, :100]
    assert not np.allclose(flights[0], flights[1])  # the two keys fly differently


def test_an_interruption_mid_burst_resumes_with_the_same_bits(trainer, seeds_trained_together,
                                                              keys, tmp_path):
    path = str(tmp_path / "training.npz")

    def stop_at_second_line(line):
        if "iteration 120/" in line:  # saved after iteration 120, inside the burst
            raise Interrupted(line)

    with pytest.raises(Interrupted):
        run_training(trainer, keys[:2], progress=stop_at_second_line, print_every_s=0.0,
                     chunk=60, checkpoint=path)
    lines = []
    resumed, timing = run_training(trainer, keys[:2], progress=lines.append, chunk=50,
                                   checkpoint=path)
    assert timing["resumed_from"] == 120 and "resumed from" in lines[0]
    assert "iteration 120/201" in lines[0]
    assert_trees_equal(seeds_trained_together[0], resumed)


def test_a_seed_does_not_depend_on_the_seeds_beside_it(trainer, seeds_trained_together, keys):
    """Seed 0 trained beside seed 1 or beside seed 2 (the same compiled program) ends equal."""
    together = seeds_trained_together[0]
    other_partner, _ = run_training(trainer, keys[::2], progress=None, chunk=60)
    first = lambda tree: jax.tree.map(lambda x: x[0], tree)
    assert_trees_equal(first(together), first(other_partner))
    second = lambda tree: np.asarray(tree["metrics"]["mean_reward"][1])
    assert not np.allclose(second(together), second(other_partner), equal_nan=True)


def test_a_seed_trained_alone_matches_it_trained_with_others(trainer, seeds_trained_together,
                                                             keys):
    """One seed in a program of its own (another compilation, so float rounding differs)
    against the same seed vmapped beside another: its random flight agrees to rounding and its
    model after the burst of updates and the planned steps stays close."""
    alone, _ = run_training(trainer, keys[:1], progress=None, chunk=60)
    together = jax.tree.map(lambda x: x[:1], seeds_trained_together[0])
    for name in ("mean_reward", "episode_return"):
        np.testing.assert_allclose(alone["metrics"][name][:, :100],
                                   together["metrics"][name][:, :100], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(alone["metrics"]["model_loss"][:, 100:],
                               together["metrics"]["model_loss"][:, 100:], rtol=0.05)
    for a, b in zip(jax.tree.leaves(alone["policy_params"]),
                    jax.tree.leaves(together["policy_params"]), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0.05, atol=2e-3)


def test_training_teaches_the_reward_head_the_task_reward(trainer, seeds_trained_together,
                                                         env_params, keys):
    """On fresh random-action transitions, the trained reward head's error falls far below the
    untrained one's (zero output layer: it predicts 0).

    The full agent does not beat the untrained one on a budget this short: this environment's
    reward r_t does not depend on a_t at all (the action acts from the next frame), so the
    planner's choices hinge on small learned differences that need far more data (see
    docs/tdmpc2.md)."""
    trained = seeds_trained_together[0]["policy_params"]
    env = AttitudeEnv()

    def transitions(key):
        obs, env_state = env.reset(key, env_params)

        def step(carry, k):
            obs, env_state = carry
            action = jax.random.uniform(k, (2,), minval=-1.0, maxval=1.0)
            next_obs, env_state, reward, *_ = env.step(k, env_state, action, env_params)
            return (next_obs, env_state), (obs, action, reward)

        return jax.lax.scan(step, (obs, env_state), jax.random.split(key, 300))[1]

    obs, action, reward = jax.jit(transitions)(jax.random.PRNGKey(7))

    def reward_error(params):
        z = wm.encode(TRAIN_CONFIG, params, obs)
        predicted = wm.two_hot_inv(TRAIN_CONFIG, wm.reward_logits(params, z, action))
        return float(jnp.mean(jnp.abs(predicted - reward)))

    untrained = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(
        keys[:2], trainer.default_hyper)[0].params
    for i in range(2):
        before = reward_error(jax.tree.map(lambda x: x[i], untrained))
        after = reward_error(jax.tree.map(lambda x: x[i], trained))
        np.testing.assert_allclose(before, float(jnp.mean(jnp.abs(reward))), rtol=1e-5)
        assert after < 0.5 * before, (before, after)
