"""TD-MPC2 (tiny preset): model pieces, the planner on a known reward, the settings (the
paper's and ours), environment batching and held actions, and training behaviour."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import AttitudeEnv, make_params
from x8jax.agents import registry, tdmpc2
from x8jax.agents.host_loop import run_training
from x8jax.agents.tdmpc2 import losses, world_model as wm
from x8jax.agents.tdmpc2.config import heuristic_discount
from x8jax.agents.tdmpc2.losses import running_scale
from x8jax.agents.tdmpc2.planner import held, initial_mean, plan, planner_policy
from x8jax.agents.tdmpc2.train import (collect_actions, empty_replay, env_step, init_state,
                                       make_optimizers, sample_batch)
from x8jax.task.env import ACTION_SIZE, OBS_NAMES, OBS_SIZE
from x8jax.task.policies import Policy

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
    @jax.jit
    def latents():
        params = wm.init_params(TINY, jax.random.PRNGKey(1), OBS_SIZE, ACTION_SIZE)
        obs = jax.random.normal(jax.random.PRNGKey(2), (3, OBS_SIZE)) * 10
        z = wm.encode(TINY, params, obs)
        return z, wm.next_latent(TINY, params, z, jnp.ones((3, ACTION_SIZE)))
    for latent in latents():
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


def test_the_entropy_term_scales_the_gaussian_log_prob_by_the_action_dimension():
    """As the paper's TD-MPC2 code: A (sum(-eps^2 / 2 - log_std) - log(2 pi) / 2) minus the tanh
    correction; ``log_prob`` stays the true log-density of the squashed sample."""
    params = wm.init_params(TINY, jax.random.PRNGKey(3), OBS_SIZE, ACTION_SIZE)
    params["policy"]["out"] = {**params["policy"]["out"], "b": jnp.array([0.3, -0.5, 0.4, -0.8])}
    z = jax.random.uniform(jax.random.PRNGKey(5), (6, TINY.latent_dim))
    key = jax.random.PRNGKey(4)
    sample = wm.policy_prior(TINY, params["policy"], z, key)
    mean, raw = jnp.split(wm.apply_mlp(params["policy"], z), 2, axis=-1)
    log_std = -10.0 + 6.0 * (jnp.tanh(raw) + 1.0)
    eps = jax.random.normal(key, mean.shape)
    u = mean + eps * jnp.exp(log_std)
    log_det = jnp.log(1.0 - jnp.tanh(u) ** 2).sum(-1)
    residual = (-0.5 * eps ** 2 - log_std).sum(-1)
    np.testing.assert_allclose(sample.scaled_log_prob,
                               2 * (residual - 0.5 * np.log(2 * np.pi)) - log_det, rtol=1e-5)
    np.testing.assert_allclose(sample.log_prob, residual - np.log(2 * np.pi) - log_det,
                               rtol=1e-5)


def test_the_running_scale_clamps_each_range_at_1_before_averaging():
    """A batch whose 5-95 % range is below 1 leaves a scale of 1 at 1 (averaging first would
    pull it below); a wider one moves it by tau towards its range."""
    narrow, wide = jnp.linspace(0.0, 0.2, 64), jnp.linspace(0.0, 4.0, 101)
    assert float(running_scale(TINY, jnp.asarray(1.0), narrow)) == 1.0
    np.testing.assert_allclose(running_scale(TINY, jnp.asarray(1.0), wide),
                               1.0 + TINY.tau * (3.6 - 1.0), rtol=1e-5)


def test_obs_scaling_centres_and_scales_the_airspeed_before_the_encoder():
    scaled = TINY.replace(obs_scaling=True)
    params = wm.init_params(TINY, jax.random.PRNGKey(1), OBS_SIZE, ACTION_SIZE)
    obs = jax.random.normal(jax.random.PRNGKey(2), (5, OBS_SIZE))
    obs = obs.at[:, OBS_NAMES.index("airspeed_kmh")].add(60.0)
    expected = obs.at[:, OBS_NAMES.index("airspeed_kmh")].add(-60.0)
    expected = expected.at[:, OBS_NAMES.index("airspeed_kmh")].divide(10.0)
    np.testing.assert_allclose(wm.encode(scaled, params, obs), wm.encode(TINY, params, expected),
                               rtol=1e-5, atol=1e-7)
    assert not np.allclose(wm.encode(scaled, params, obs), wm.encode(TINY, params, obs))


def test_policy_prior_log_prob_is_finite_where_tanh_saturates():
    params = wm.init_params(TINY, jax.random.PRNGKey(3), OBS_SIZE, ACTION_SIZE)
    last = params["policy"]["out"]
    params["policy"]["out"] = {**last, "b": jnp.array([40.0, -40.0, 3.0, 3.0])}
    z = wm.encode(TINY, params, jnp.zeros((4, OBS_SIZE)))
    sample = wm.policy_prior(TINY, params["policy"], z, jax.random.PRNGKey(4))
    assert bool(jnp.all(jnp.isfinite(sample.log_prob)))
    assert bool(jnp.all(jnp.isfinite(sample.scaled_log_prob)))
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
        prior_mean_action=lambda p, z: jnp.zeros(z.shape[:-1] + (2,), z.dtype),
        value=lambda p, z, a, key: jnp.zeros(z.shape[:-1], z.dtype))


def test_the_pre_tanh_penalty_pulls_a_saturated_prior_back_and_is_off_by_default():
    """``prior_mean_coef`` adds that weight times the rho-weighted mean square of the prior's
    pre-tanh mean (reported as ``prior_pre_tanh`` either way); on a prior saturated at mean 3,
    where tanh passes back almost none of Q's gradient, it is what moves the mean down."""
    params = wm.init_params(TINY, jax.random.PRNGKey(3), OBS_SIZE, ACTION_SIZE)
    params["policy"]["out"] = {**params["policy"]["out"], "b": jnp.array([3.0, 3.0, 0.0, 0.0])}
    latents = wm.encode(TINY, params, jax.random.normal(jax.random.PRNGKey(6),
                                                         (TINY.horizon + 1, 8, OBS_SIZE)))
    mask = jnp.ones((TINY.horizon, 8))

    def loss(policy, config):
        return losses.policy_loss(policy, params["q"], latents, mask, jnp.asarray(1.0), config,
                                  jax.random.PRNGKey(7))

    penalised = TINY.replace(prior_mean_coef=0.1)
    (plain, (_, terms)), plain_grad = jax.value_and_grad(loss, has_aux=True)(params["policy"], TINY)
    (pulled, _), pulled_grad = jax.value_and_grad(loss, has_aux=True)(params["policy"], penalised)
    rho = TINY.rho ** jnp.arange(TINY.horizon + 1)
    mean = jnp.split(wm.apply_mlp(params["policy"], latents), 2, axis=-1)[0]
    expected = jnp.mean(rho * jnp.square(mean).mean(axis=(-2, -1)))
    np.testing.assert_allclose(terms["prior_pre_tanh"], expected, rtol=1e-5)
    assert float(terms["prior_pre_tanh"]) > 0.9 * 9.0 * float(rho.mean())  # mean ~3: saturated
    np.testing.assert_allclose(pulled - plain, 0.1 * expected, rtol=1e-4)
    # Gradient descent lowers the mean's bias with the penalty, and far more than without it.
    plain_step, pulled_step = (g["out"]["b"][:2] for g in (plain_grad, pulled_grad))
    assert bool(jnp.all(pulled_step > 0))
    assert bool(jnp.all(pulled_step > 10 * jnp.abs(plain_step)))
    assert "prior_mean_coef" not in TINY.to_dict()  # off: no config id changes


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


def test_the_evaluation_action_is_a_drawn_elite_or_the_weighted_mean():
    """'elite' (the reference) flies one elite's first step, 'mean' (ours) the refitted mean's;
    training (explore) ignores the setting."""
    model = fixed_model(jnp.array([0.3, -0.2]))
    args = (None, jnp.zeros(4), initial_mean(TINY), jax.random.PRNGKey(8))
    elite, mean = plan(TINY, model, *args, explore=False)
    mean_action, same_mean = plan(TINY.replace(eval_action="mean"), model, *args, explore=False)
    np.testing.assert_array_equal(same_mean, mean)
    np.testing.assert_array_equal(mean_action, mean[0])
    assert not np.allclose(elite, mean[0])
    np.testing.assert_array_equal(
        plan(TINY.replace(eval_action="mean"), model, *args, explore=True)[0],
        plan(TINY, model, *args, explore=True)[0])


def test_planner_starts_from_the_shifted_mean_or_the_prior():
    """One iteration on a flat reward with all samples elite leaves the mean near its start:
    the previous mean shifted (the reference), or the prior's deterministic actions
    (``plan_start``, ours)."""
    config = TINY.replace(num_samples=4096, num_elites=4096, num_pi_trajs=0, iterations=1,
                          temperature=0.0, max_std=0.05)
    prior = jnp.array([0.4, -0.3])
    flat = fixed_model(jnp.zeros(2))._replace(
        reward=lambda p, z, a: jnp.zeros(a.shape[:-1]),
        prior_mean_action=lambda p, z: jnp.broadcast_to(prior, z.shape[:-1] + (2,)))
    previous = jnp.array([[9.0, 9.0], [0.5, -0.2], [0.1, 0.3]])
    key = jax.random.PRNGKey(6)
    _, mean = plan(config, flat, None, jnp.zeros(4), previous, key, False)
    np.testing.assert_allclose(mean, [[0.5, -0.2], [0.1, 0.3], [0.0, 0.0]], atol=0.01)
    _, mean = plan(config.replace(plan_start="prior"), flat, None, jnp.zeros(4), previous, key,
                   False)
    np.testing.assert_allclose(mean, jnp.broadcast_to(prior, mean.shape), atol=0.01)


def test_the_evaluation_flies_the_eval_planner():
    config = TINY.replace(eval_num_samples=64, eval_num_elites=16, eval_num_pi_trajs=2,
                          eval_iterations=3, eval_max_std=0.2, eval_plan_start="prior")
    evaluation = config.for_evaluation()
    assert (evaluation.num_samples, evaluation.num_elites, evaluation.num_pi_trajs,
            evaluation.iterations, evaluation.max_std, evaluation.plan_start) == (
        64, 16, 2, 3, 0.2, "prior")
    assert ALGORITHM.policy(config) is planner_policy(config)
    prior = config.replace(eval_action="prior")  # ours: the prior alone, no planning
    assert ALGORITHM.policy(prior) is tdmpc2.prior_policy(prior)
    params = wm.init_params(config, jax.random.PRNGKey(1), OBS_SIZE, ACTION_SIZE)
    obs, key = jnp.linspace(-1.0, 1.0, OBS_SIZE), jax.random.PRNGKey(3)
    policy, model = planner_policy(config), wm.model_functions(config)

    @jax.jit
    def actions(params):  # different sizes draw different samples: only one can match
        return (policy.act(params, policy.init(key), obs, key)[0],
                plan(evaluation, model, params, obs, initial_mean(config), key, False)[0])

    flown, with_eval_sizes = actions(params)
    np.testing.assert_array_equal(flown, with_eval_sizes)
    # The paper preset evaluates with its Table-5 planner; tiny keeps its own.
    paper = tdmpc2.TDMPC2Config.preset("paper").for_evaluation()
    assert (paper.num_samples, paper.num_elites, paper.num_pi_trajs, paper.iterations,
            paper.max_std, paper.plan_start) == (512, 64, 24, 6, 2.0, "shifted")
    assert TINY.for_evaluation() == TINY


def test_the_discount_follows_the_episode_length_rule_or_a_name():
    """TD-MPC2's rule clip((T/5 - 1) / (T/5), 0.95, 0.995) on T decisions per episode."""
    assert heuristic_discount(2000) == 0.995 and heuristic_discount(500) == pytest.approx(0.99)
    assert heuristic_discount(50) == 0.95
    paper = tdmpc2.TDMPC2Config.preset("paper")
    assert paper.discount == "heuristic" and paper.gamma == 0.995
    assert paper.replace(discount="table5").gamma == 0.99
    assert paper.replace(discount=0.97).gamma == 0.97
    # Held actions shorten the episode in decisions: 2000 frames / 4 = 500 decisions.
    assert paper.replace(action_repeat=4, steps_per_iteration=250).gamma == pytest.approx(0.99)


class FrameCountingEnv:
    """A stand-in for `AttitudeEnv` with the same ``reset`` / ``step``: the observation holds
    the episode's frame count (entry 0), the episode number (1) and the last action (10, 11);
    the reward is -frame / 10; an episode ends after ``max_steps`` frames and resets at once,
    its last observation in ``info["final_obs"]``."""

    def __init__(self, max_steps: int):
        self.max_steps = max_steps

    @staticmethod
    def observe(frame, episode, action):
        return jnp.zeros(OBS_SIZE).at[0].set(frame).at[1].set(episode).at[10:12].set(action)

    def reset(self, key, params):
        start = (jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))
        return self.observe(0, 0, jnp.zeros(ACTION_SIZE)), start

    def step(self, key, state, action, params):
        frame, episode = state[0] + 1, state[1]
        obs, ended = self.observe(frame, episode, action), frame >= self.max_steps
        first = self.observe(0, episode + 1, jnp.zeros(ACTION_SIZE))
        return (jnp.where(ended, first, obs), (jnp.where(ended, 0, frame), episode + ended),
                -frame / 10.0, jnp.zeros((), bool), ended, {"final_obs": obs})


def test_environments_step_as_one_batch_holding_each_action():
    """2 environments, action repeat 3, 4-frame episodes, 3 vector steps: each vector step
    stores one transition per environment, the rewards of its held frames summed; the episode
    that ends at frame 4 skips frames 5 and 6, and the next step starts the new one."""
    config = TINY.replace(num_envs=2, action_repeat=3, buffer_size=64, seed_steps=600,
                          total_steps=1800)
    env = FrameCountingEnv(max_steps=4)
    action = jnp.array([[0.5, -0.25], [-0.75, 0.125]])

    def vector_step(state, k):
        state, frames = env_step(config, env, None, state, action,
                                 jnp.ones_like(state.plan_mean), k)
        return state, (frames, state.obs, state.plan_mean, state.episodes.episode_length)

    @jax.jit
    def three_steps(key):
        state = init_state(config, make_optimizers(config), env, None, key)
        return jax.lax.scan(vector_step, state, jax.random.split(key, 3))

    state, (frames, obs, plan_mean, lengths) = three_steps(jax.random.PRNGKey(0))
    assert state.obs.shape == (2, OBS_SIZE) and state.plan_mean.shape == (2, 3, ACTION_SIZE)
    np.testing.assert_array_equal(frames["live"][:, 0], [[1, 1, 1], [1, 0, 0], [1, 1, 1]])
    np.testing.assert_array_equal(frames["done"][:, 0], [[0, 0, 0], [1, 0, 0], [0, 0, 0]])
    np.testing.assert_allclose(frames["reward"][:, 0], [[-0.1, -0.2, -0.3], [-0.4, 0, 0],
                                                        [-0.1, -0.2, -0.3]], rtol=1e-6)
    np.testing.assert_array_equal(frames["finished_length"][1, :, 0], [4, 4])
    np.testing.assert_allclose(frames["finished_return"][1, :, 0], [-1.0, -1.0], rtol=1e-6)
    np.testing.assert_array_equal(lengths, [[3, 3], [0, 0], [3, 3]])
    stored = jax.tree.map(lambda x: np.asarray(x[:3]), state.buffer.data)
    np.testing.assert_allclose(stored["reward"], [[-0.6, -0.6], [-0.4, -0.4], [-0.6, -0.6]],
                               rtol=1e-6)
    np.testing.assert_array_equal(stored["done"], [[0, 0], [1, 1], [0, 0]])
    np.testing.assert_array_equal(stored["obs"][:, :, :2], [[[0, 0]] * 2, [[3, 0]] * 2,
                                                            [[0, 1]] * 2])
    np.testing.assert_array_equal(stored["next_obs"][:, :, :2], [[[3, 0]] * 2, [[4, 0]] * 2,
                                                                 [[3, 1]] * 2])
    np.testing.assert_array_equal(stored["action"], np.broadcast_to(action, (3, 2, 2)))
    np.testing.assert_array_equal(obs[-1, :, 10:12], action)  # the command, held
    assert float(jnp.abs(plan_mean[1]).max()) == 0.0 and float(plan_mean[2].min()) == 1.0


def test_collection_plans_each_environment_or_samples_the_prior():
    """``collect_with="planner"`` (the reference's) acts each environment's exploring plan and
    carries its mean; ``"prior"`` (ours) acts a sample of the prior at each observation, no
    plan, and keeps the warm starts as they were."""
    planner = TINY.replace(num_envs=4)
    prior = planner.replace(collect_with="prior")
    env, params = AttitudeEnv(), make_params("nominal")
    state = init_state(planner, make_optimizers(planner), env, params, jax.random.PRNGKey(0))
    state = state.replace(plan_mean=jnp.full_like(state.plan_mean, 0.5))
    key = jax.random.PRNGKey(1)
    act = jax.jit(lambda c: collect_actions(c, wm.model_functions(c), state, key),
                  static_argnums=0)
    sampled, kept = act(prior)
    z = wm.encode(prior, state.params, state.obs)
    expected = wm.policy_prior(prior, state.params["policy"], z, key).action
    np.testing.assert_allclose(sampled, expected, rtol=1e-5, atol=1e-7)  # jit against eager
    np.testing.assert_array_equal(kept, state.plan_mean)
    planned, means = act(planner)
    assert planned.shape == (4, ACTION_SIZE) and not np.allclose(planned, sampled)
    assert not np.allclose(means, state.plan_mean)  # the plans' means, for the next warm start


def test_sampled_windows_follow_one_environment_each():
    config = TINY.replace(num_envs=2, buffer_size=40, batch_size=256)
    t = jnp.arange(20.0)[:, None] + jnp.array([0.0, 100.0])  # environment 1 is offset by 100
    transitions = {"obs": jnp.repeat(t[..., None], OBS_SIZE, -1),
                   "action": jnp.zeros((20, 2, ACTION_SIZE)), "reward": t,
                   "next_obs": jnp.repeat(t[..., None] + 1.0, OBS_SIZE, -1),
                   "done": jnp.zeros((20, 2), bool)}
    batch = jax.jit(lambda key: sample_batch(empty_replay(config, jnp.float32).add(transitions),
                                             key, config))(jax.random.PRNGKey(0))
    first = batch.obs[0, :, 0]
    np.testing.assert_allclose(batch.obs[:, :, 0], first[None] + jnp.arange(4.0)[:, None])
    np.testing.assert_allclose(batch.reward, batch.obs[:-1, :, 0])
    assert bool((first < 100).any()) and bool((first >= 100).any())


def test_a_held_policy_decides_every_k_steps():
    counting = Policy(init=lambda key: jnp.zeros(()),
                      act=lambda p, calls, obs, key: (jnp.full((ACTION_SIZE,), calls + 1.0),
                                                      calls + 1.0))
    policy = held(counting, 3)
    state, actions = policy.init(jax.random.PRNGKey(0)), []
    for _ in range(7):
        action, state = policy.act(None, state, jnp.zeros(OBS_SIZE), jax.random.PRNGKey(1))
        actions.append(float(action[0]))
    assert actions == [1, 1, 1, 2, 2, 2, 3]
    assert held(counting, 1) is counting


def test_a_held_policy_plans_only_on_decision_steps_under_vmap():
    """Episodes vmapped (the evaluation) keep the decision a real `lax.cond`, not a select that
    would plan every step: the step count is never batched."""
    def rollout(key):
        policy = held(Policy(init=lambda key: jnp.zeros(()),
                             act=lambda p, s, obs, key: (jnp.tanh(obs[:ACTION_SIZE]) + s, s)), 2)

        def step(state, obs):
            action, state = policy.act(None, state, obs, key)
            return state, action
        return jax.lax.scan(step, policy.init(key), jax.random.normal(key, (4, OBS_SIZE)))[1]

    jaxpr = str(jax.make_jaxpr(jax.vmap(rollout))(jax.random.split(jax.random.PRNGKey(0), 3)))
    assert " cond[" in jaxpr


def test_replayed_batch_starts_at_o0_then_holds_the_true_next_observations():
    config = TINY.replace(buffer_size=8, batch_size=256)
    i = jnp.arange(11.0)  # the ring wraps: it holds transitions 3..10
    transitions = {"obs": jnp.repeat(i[:, None], OBS_SIZE, 1), "action": jnp.zeros((11, 2)),
                   "reward": i, "next_obs": jnp.repeat(i[:, None] + 0.5, OBS_SIZE, 1),
                   "done": i == 5}
    transitions = jax.tree.map(lambda x: x[:, None], transitions)  # one environment

    @jax.jit
    def replayed(transitions):  # one program: eagerly, each operation compiles on its own
        buffer = empty_replay(config, jnp.float32)
        buffer = buffer.add(jax.tree.map(lambda x: x[:6], transitions))
        buffer = buffer.add(jax.tree.map(lambda x: x[6:], transitions))
        return sample_batch(buffer, jax.random.PRNGKey(0), config)
    batch = replayed(transitions)
    first = batch.obs[0, :, 0]
    assert batch.obs.shape == (config.horizon + 1, 256, OBS_SIZE)
    assert float(first.min()) >= 3 and float(first.max()) <= 8
    np.testing.assert_allclose(batch.reward, first[None] + jnp.arange(3)[:, None])
    np.testing.assert_allclose(batch.obs[1:, :, 0], batch.reward + 0.5)
    starts_at_4 = first == 4  # crosses the episode end at 5: its step 2 is masked
    assert bool(starts_at_4.any())
    np.testing.assert_array_equal(batch.mask[:, starts_at_4].T,
                                  np.tile([1.0, 1.0, 0.0], (int(starts_at_4.sum()), 1)))


def test_n_step_targets_sum_the_rewards_inside_the_episode_then_bootstrap():
    """td_steps 3 over a window of horizon 3 + 2 steps whose episode ends at step 2: step 0
    sums r0..r2 and bootstraps at z3 with gamma^3; steps 1 and 2 are cut at the end and
    bootstrap at z3 too (gamma^2, gamma^1). td_steps 1 is r_t + gamma Q(z_{t+1})."""
    config, batch = TINY.replace(td_steps=3), 4
    params = wm.init_params(config, jax.random.PRNGKey(0), OBS_SIZE, ACTION_SIZE)
    next_z = wm.encode(config, params, jax.random.normal(jax.random.PRNGKey(1), (5, batch,
                                                                                   OBS_SIZE)))
    reward = jnp.arange(1.0, 6.0)[:, None] * jnp.ones((1, batch))
    mask = jnp.array([1.0, 1.0, 1.0, 0.0, 0.0])[:, None] * jnp.ones((1, batch))
    key = jax.random.PRNGKey(2)
    targets = jax.jit(lambda c, z, r, m: losses.td_targets(c, params, params["q"], z, r, m, key),
                      static_argnums=0)
    one_step = config.replace(td_steps=1)
    # Q at z_t with step t's draws (prior action, heads): no reward, no step, discount 1.
    q_at = lambda z: np.asarray(targets(one_step, z, jnp.zeros((3, batch)), jnp.zeros((3, batch))))
    at_z3 = q_at(jnp.broadcast_to(next_z[2], next_z.shape))
    g = config.gamma
    three = np.asarray(targets(config, next_z, reward, mask))
    np.testing.assert_allclose(three[0], 1 + 2 * g + 3 * g ** 2 + g ** 3 * at_z3[0], rtol=1e-5)
    np.testing.assert_allclose(three[1], 2 + 3 * g + g ** 2 * at_z3[1], rtol=1e-5)
    np.testing.assert_allclose(three[2], 3 + g * at_z3[2], rtol=1e-5)
    one = np.asarray(targets(one_step, next_z, reward[:3], mask[:3]))
    np.testing.assert_allclose(one, reward[:3] + g * q_at(next_z[:3]), rtol=1e-5)


def test_presets_round_trip_and_the_registry_applies_variants():
    assert tdmpc2.TDMPC2Config.preset("paper") == tdmpc2.TDMPC2Config()
    quick = tdmpc2.TDMPC2Config.preset("quick", caps_coef=0.05)
    assert tdmpc2.TDMPC2Config.from_dict(quick.to_dict()) == quick
    assert ALGORITHM.config("quick", "caps") == quick
    assert ALGORITHM.config("tiny", total_steps=600) == TINY.replace(total_steps=600)
    for name in tdmpc2.TDMPC2Config.PRESETS:
        config = tdmpc2.TDMPC2Config.preset(name)
        assert config.env_steps_after(config.num_iterations) == config.total_steps
    assert "fast" in tdmpc2.TDMPC2Config.PRESETS


def test_env_steps_count_frames_of_every_environment():
    """4 environments x action repeat 2 x 5 vector steps = 40 frames per iteration; the burst
    (as many iterations as the seed phase) steps none."""
    config = TINY.replace(num_envs=4, action_repeat=2, updates_per_step=3, total_steps=800,
                          seed_steps=400, buffer_size=800)
    assert config.env_steps_per_iteration == 40 and config.seed_iterations == 10
    assert config.num_iterations == 10 + 10 + 10
    assert [config.env_steps_after(i) for i in (0, 10, 20, 21, 30)] == [0, 400, 400, 440, 800]


def test_edge_targets_put_the_training_episodes_targets_in_the_hard_class():
    trainer = tdmpc2.make_trainer(TINY.replace(num_envs=4, edge_targets=1.0),
                                  make_params("nominal"))
    state, _ = trainer.init(jax.random.PRNGKey(0), ())
    targets = np.degrees(np.asarray(state.env_state.target))
    assert targets.shape == (4, 2) and (np.abs(targets) >= (45 - 1e-4, 25 - 1e-4)).all()
    state, _ = tdmpc2.make_trainer(TINY.replace(num_envs=4), make_params("nominal")).init(
        jax.random.PRNGKey(0), ())  # the paper's U(range): not all in the band
    assert (np.abs(np.degrees(np.asarray(state.env_state.target))) < (45, 25)).any(axis=1).any()
    with pytest.raises(ValueError, match="tdmpc2.edge_targets=-0.1 is out of range: must be "
                                         "in \\[0, 1\\]"):
        ALGORITHM.config("tiny", edge_targets=-0.1)


def test_bad_settings_are_rejected_with_the_allowed_values():
    with pytest.raises(ValueError, match="preset 'huge'"):
        ALGORITHM.config("huge")
    with pytest.raises(ValueError, match="variant 'fancy'"):
        ALGORITHM.config("tiny", "fancy")
    with pytest.raises(ValueError, match="unknown TDMPC2Config settings \\['latent'\\]"):
        ALGORITHM.config("tiny", latent=3)
    with pytest.raises(ValueError, match="num_elites"):
        ALGORITHM.config("tiny", num_elites=1000)
    with pytest.raises(ValueError, match="eval_num_elites 100 must lie in \\[1, "
                                         "eval_num_samples 32\\]"):
        ALGORITHM.config("tiny", eval_num_elites=100)
    with pytest.raises(ValueError, match="eval_max_std 0.01 must be at least min_std 0.05"):
        ALGORITHM.config("tiny", eval_max_std=0.01)
    with pytest.raises(ValueError, match="eval_plan_start 'policy' must be one of "
                                         "\\['shifted', 'prior'\\]"):
        ALGORITHM.config("tiny", eval_plan_start="policy")
    with pytest.raises(ValueError, match="steps_per_iteration x num_envs x action_repeat = 300 "
                                         "x 1 x 1 = 300 must divide seed_steps = 500 and "
                                         "total_steps = 2000"):
        tdmpc2.TDMPC2Config.preset("tiny", steps_per_iteration=300)
    with pytest.raises(ValueError, match="discount 'paper'.*\\['heuristic', 'table5'\\]"):
        ALGORITHM.config("tiny", discount="paper")
    with pytest.raises(ValueError, match="discount 1.5 must be a number in \\(0, 1\\]"):
        ALGORITHM.config("tiny", discount=1.5)
    with pytest.raises(ValueError, match="num_envs must be a positive integer, got 0"):
        ALGORITHM.config("tiny", num_envs=0)
    with pytest.raises(ValueError,
                       match="eval_action 'best' must be one of \\['elite', 'mean', 'prior'\\]"):
        ALGORITHM.config("tiny", eval_action="best")
    with pytest.raises(ValueError,
                       match="collect_with 'mpc' must be one of \\['planner', 'prior'\\]"):
        ALGORITHM.config("tiny", collect_with="mpc")
    with pytest.raises(ValueError, match="horizon \\+ td_steps - 1 = 12 steps"):
        ALGORITHM.config("tiny", td_steps=10, buffer_size=12)


def test_variants_change_what_they_should():
    params = make_params("nominal")
    assert ALGORITHM.config("tiny", "caps").caps_coef == 0.05
    np.testing.assert_allclose(ALGORITHM.train_params("avp", params).reward_clips,
                               [0.25, 0.25, 0.5])
    assert ALGORITHM.train_params("caps", params) is params


# ---------------------------------------------------------------- training (one shared budget)

# Seed steps, the burst and a few planned steps, in iterations of 5: 100 + 100 + 1.
# 2-step value targets (ours): the training tests then run the n-step path, whose 1-step case
# (the reference's) `test_n_step_targets_...` checks against r + gamma Q.
TRAIN_CONFIG = TINY.replace(total_steps=505, seed_steps=500, buffer_size=4000, td_steps=2)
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


def test_training_teaches_the_reward_head_the_task_reward(trainer, seeds_trained_together,
                                                         env_params, keys):
    """On fresh random-action transitions, the trained reward head's error falls well below the
    untrained one's (zero output layer: it predicts 0), whatever the discount (0.975, 0.99 and
    0.995 measured the same to 6 digits on these seeds).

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

    @jax.jit
    @jax.vmap
    def reward_error(params):  # per seed
        z = wm.encode(TRAIN_CONFIG, params, obs)
        predicted = wm.two_hot_inv(TRAIN_CONFIG, wm.reward_logits(params, z, action))
        return jnp.mean(jnp.abs(predicted - reward))

    untrained = jax.jit(jax.vmap(trainer.init, in_axes=(0, None)))(
        keys[:2], trainer.default_hyper)[0].params
    before, after = np.asarray(reward_error(untrained)), np.asarray(reward_error(trained))
    np.testing.assert_allclose(before, float(jnp.mean(jnp.abs(reward))), rtol=1e-5)
    assert np.all(after < 0.6 * before), (before, after)  # measured 0.54 and 0.29 of it
