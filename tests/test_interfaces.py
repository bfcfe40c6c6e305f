"""The Gymnasium and gymnax interfaces: check_env, an SB3-style vector loop, bit-for-bit
agreement with the JAX env, and a PureJaxRL-style PPO written against the gymnax interface."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import AttitudeEnv, make_params
from x8jax.interop.gymnax_env import Box, GymnaxAttitudeEnv, observation_bounds

gym = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from x8jax.interop import gymnasium_env  # noqa: E402
from x8jax.interop.gymnasium_env import (ENV_IDS, AttitudeGymEnv, AttitudeVectorEnv,  # noqa: E402
                                 env_id)

NUM_ENVS = 16
WIND_ID = "x8jax/Attitude-turbulence-severe-v0"


def test_ids_cover_the_scenarios_and_bad_ids_fail_clearly():
    assert len(ENV_IDS) == 15 and set(ENV_IDS) <= set(gym.registry)
    for name in ("x8jax/Attitude-nominal-v0", WIND_ID, "x8jax/Attitude-gusts-light-v0",
                 "x8jax/Attitude-wind-off-v0", "x8jax/Attitude-turbulence_mix-v0"):
        assert name in ENV_IDS
    assert env_id("gusts", "moderate") == "x8jax/Attitude-gusts-moderate-v0"
    gymnasium_env.register_envs()  # idempotent
    with pytest.raises(ValueError, match="unknown scenario 'storm'"):
        env_id("storm")
    with pytest.raises(ValueError, match="level 'off' only"):
        env_id("gusts_mix", "light")
    with pytest.raises(ValueError, match="unknown scenario"):
        AttitudeGymEnv("storm")
    with pytest.raises(gym.error.Error):
        gym.make("x8jax/Attitude-storm-v0")
    with pytest.raises(ValueError, match="not both"):
        AttitudeGymEnv(params=make_params("nominal"), max_steps=10)


@pytest.mark.parametrize("name", ["x8jax/Attitude-nominal-v0", WIND_ID])
def test_check_env_passes(name):
    env = gym.make(name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert not caught, [str(w.message) for w in caught]
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs in env.observation_space
    with pytest.raises(ValueError, match="action must have shape"):
        env.unwrapped.step(np.zeros(3))


def test_vector_env_sb3_style_loop_10k_steps():
    """reset, random actions, same-step auto-reset: 16 envs x 625 steps."""
    envs = gym.make_vec("x8jax/Attitude-gusts-severe-v0", num_envs=NUM_ENVS, max_steps=100)
    assert isinstance(envs, AttitudeVectorEnv)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    assert envs.single_action_space.shape == (2,) and envs.action_space.shape == (NUM_ENVS, 2)
    obs, _ = envs.reset(seed=0)
    envs.action_space.seed(0)
    episodes = 0
    for _ in range(625):
        obs, rewards, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert obs.shape == (NUM_ENVS, 14) and rewards.shape == (NUM_ENVS,)
        assert obs in envs.observation_space and not terminated.any()
        done = terminated | truncated
        if done.any():
            episodes += int(done.sum())
            assert np.array_equal(info["_final_obs"], done)
            assert all(info["final_obs"][i].shape == (14,) for i in np.flatnonzero(done))
            assert np.array_equal(info["final_info"]["_out_of_bounds"], done)
            assert np.all(obs[done, 10:12] == 0.0)  # a fresh episode: no last action yet
        else:
            assert "final_obs" not in info
    assert episodes >= NUM_ENVS * 6  # 100-step episodes (earlier if out of bounds)
    with pytest.raises(ValueError, match="action must have shape"):
        envs.step(np.zeros((NUM_ENVS - 1, 2)))
    with pytest.raises(TypeError, match="one int"):
        envs.reset(seed=[1, 2])


def test_vector_episode_equals_the_jax_env_bit_for_bit():
    """The documented key scheme, flown with jax.vmap(AttitudeEnv.step) step by step."""
    seed, steps, max_steps = 7, 25, 20
    params = make_params("gusts", "severe", max_steps=max_steps)
    envs = AttitudeVectorEnv(NUM_ENVS, params=params)
    t = np.arange(steps)[:, None, None]
    actions = (0.3 * np.sin(0.2 * t + np.arange(NUM_ENVS)[None, :, None] + np.array([0, 1])))
    actions = actions.astype(np.float32)

    obs0, _ = envs.reset(seed=seed)
    got = [envs.step(a) for a in actions]

    # The JAX env, keys split as the module docstring says. Its own jit of the vmapped step
    # (inside a lax.scan XLA fuses differently and agrees to round-off only).
    env = AttitudeEnv()
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    key, sub = jax.random.split(jax.random.PRNGKey(seed))
    ref_obs, state = reset(jax.random.split(sub, NUM_ENVS), params)
    assert np.array_equal(obs0, np.asarray(ref_obs))
    for i, (obs, reward, terminated, truncated, info) in enumerate(got):
        key, sub = jax.random.split(key)
        ref_obs, state, ref_reward, ref_term, ref_trunc, ref_info = step(
            jax.random.split(sub, NUM_ENVS), state, jnp.asarray(actions[i]), params)
        assert np.array_equal(obs, np.asarray(ref_obs))
        assert np.array_equal(reward, np.asarray(ref_reward))
        assert np.array_equal(terminated, np.asarray(ref_term))
        assert np.array_equal(truncated, np.asarray(ref_trunc))
        for j in np.flatnonzero(truncated):
            assert np.array_equal(info["final_obs"][j], np.asarray(ref_info["final_obs"][j]))
    assert got[max_steps - 1][3].all() and not got[max_steps - 2][3].any()


# --- gymnax ---------------------------------------------------------------------------------

def test_gymnax_interface_and_spaces():
    env = GymnaxAttitudeEnv(make_params("nominal", max_steps=20))
    params = env.default_params
    assert env.name == "x8jax-Attitude" and env.num_actions == 2
    action_space, obs_space = env.action_space(params), env.observation_space(params)
    assert isinstance(action_space, Box) and action_space.shape == (2,)
    assert float(action_space.low[0]) == -1.0 and float(action_space.high[1]) == 1.0
    a = action_space.sample(jax.random.PRNGKey(0))
    assert a.shape == (2,) and a.dtype == action_space.dtype and bool(action_space.contains(a))
    low, high = observation_bounds(params)
    assert obs_space.shape == (14,) and np.array_equal(np.asarray(obs_space.high), high)
    assert low[2] == 0.0 and high[2] == 400.0 and high[3] == 35.0 and np.isfinite(high).all()
    assert bool(obs_space.contains(obs_space.sample(jax.random.PRNGKey(1))))
    infinite = Box(-jnp.inf, jnp.inf, (3,))
    assert bool(jnp.all(jnp.isfinite(infinite.sample(jax.random.PRNGKey(2)))))
    with pytest.raises(TypeError, match="EnvParams"):
        GymnaxAttitudeEnv({"max_steps": 20})


def purejaxrl_ppo(env, env_params, num_envs, num_steps, iterations, epochs, lr=1e-3):
    """``(train, evaluate)``: PPO as PureJaxRL's ppo_continuous_action writes it (GAE, clipped
    ratio, whole-batch epochs), against the gymnax interface only. ``train(key)`` gives the
    initial and trained parameters and per-step logs (loss, done, fresh-episode and
    flown-action checks of step's auto-reset); ``evaluate(params, key)`` the mean return of
    one episode per env flying the mean action."""
    import flax.linen as nn
    import optax

    gamma, lam, clip_eps = 0.99, 0.95, 0.2
    action_dim = env.action_space(env_params).shape[0]
    low, high = env.action_space(env_params).low, env.action_space(env_params).high

    class ActorCritic(nn.Module):
        @nn.compact
        def __call__(self, x):
            h = nn.tanh(nn.Dense(32)(nn.tanh(nn.Dense(32)(x))))
            mean = nn.Dense(action_dim, kernel_init=nn.initializers.normal(0.01))(h)
            log_std = self.param("log_std", nn.initializers.constant(-0.5), (action_dim,))
            value = nn.Dense(1)(nn.tanh(nn.Dense(32)(nn.tanh(nn.Dense(32)(x)))))
            return mean, log_std, value[..., 0]

    def log_prob(mean, log_std, a):
        return jnp.sum(-0.5 * ((a - mean) / jnp.exp(log_std)) ** 2 - log_std
                       - 0.5 * jnp.log(2 * jnp.pi), axis=-1)

    network = ActorCritic()
    tx = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(lr))
    # observations scaled by their bounds (a fixed NormalizeObservation): airspeed is ~60
    scale = 1.0 / env.observation_space(env_params).high
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def train(key):
        key, k_init, k_reset = jax.random.split(key, 3)
        initial = network.init(k_init, jnp.zeros(env.observation_space(env_params).shape))
        obs, env_state = reset(jax.random.split(k_reset, num_envs), env_params)

        def env_step(carry, _):
            net_params, env_state, obs, key = carry
            key, k_act, k_step = jax.random.split(key, 3)
            mean, log_std, value = network.apply(net_params, obs * scale)
            action = mean + jnp.exp(log_std) * jax.random.normal(k_act, mean.shape)
            obs2, env_state, reward, done, info = step(
                jax.random.split(k_step, num_envs), env_state, jnp.clip(action, low, high),
                env_params)
            transition = (obs * scale, action, log_prob(mean, log_std, action), value, reward,
                          done)
            # auto-reset: a finished episode hands back a fresh one (no last action yet) and
            # keeps its last observation, which flew the clipped action, in final_obs
            assert obs2.shape == (num_envs, 14) and done.shape == (num_envs,)
            fresh = jnp.all(obs2[:, 10:12] == 0.0, axis=1)
            flown = jnp.all(jnp.abs(info["final_obs"][:, 10:12]
                                    - jnp.clip(action, low, high)) < 1e-6, axis=1)
            return (net_params, env_state, obs2, key), (transition, (fresh, flown))

        def update(carry, _):
            net_params, opt_state, env_state, obs, key = carry
            (_, env_state, obs, key), (traj, (fresh, flown)) = jax.lax.scan(
                env_step, (net_params, env_state, obs, key), None, num_steps)
            t_obs, t_action, t_logp, t_value, t_reward, t_done = traj
            last_value = network.apply(net_params, obs * scale)[2]

            def gae(carry, x):
                advantage, next_value = carry
                value, reward, done = x
                delta = reward + gamma * next_value * (1 - done) - value
                advantage = delta + gamma * lam * (1 - done) * advantage
                return (advantage, value), advantage

            _, advantages = jax.lax.scan(gae, (jnp.zeros_like(last_value), last_value),
                                         (t_value, t_reward, t_done), reverse=True)
            targets = advantages + t_value

            def loss_fn(p):
                mean, log_std, value = network.apply(p, t_obs)
                ratio = jnp.exp(log_prob(mean, log_std, t_action) - t_logp)
                adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                actor = -jnp.mean(jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - clip_eps,
                                                                      1 + clip_eps) * adv))
                critic = 0.5 * jnp.mean((value - targets) ** 2)
                return actor + 0.5 * critic

            def epoch(carry, _):
                net_params, opt_state = carry
                loss, grads = jax.value_and_grad(loss_fn)(net_params)
                updates, opt_state = tx.update(grads, opt_state)
                return (optax.apply_updates(net_params, updates), opt_state), loss

            (net_params, opt_state), loss = jax.lax.scan(epoch, (net_params, opt_state), None,
                                                         epochs)
            return (net_params, opt_state, env_state, obs, key), (loss[0], t_done, fresh, flown)

        carry = (initial, tx.init(initial), env_state, obs, key)
        (trained, *_), logs = jax.lax.scan(update, carry, None, iterations)
        return initial, trained, logs

    def evaluate(net_params, key):
        obs, env_state = reset(jax.random.split(key, num_envs), env_params)

        def one(carry, k):
            obs, env_state, alive = carry
            action = jnp.clip(network.apply(net_params, obs * scale)[0], low, high)
            obs, env_state, reward, done, _ = step(jax.random.split(k, num_envs), env_state,
                                                   action, env_params)
            return (obs, env_state, alive & ~done), jnp.where(alive, reward, 0.0)

        _, rewards = jax.lax.scan(one, (obs, env_state, jnp.ones(num_envs, bool)),
                                  jax.random.split(key, int(env_params.max_steps)))
        return rewards.sum(axis=0).mean()

    return train, evaluate


@pytest.mark.slow  # training quality through the gymnax interface
def test_gymnax_purejaxrl_style_ppo_learns():
    """PureJaxRL-style PPO (16 envs x 200-step episodes, 30 iterations of 200 steps: 96k env
    steps, 4 epochs each), jitted end to end, flies the same episodes with a higher return than
    its untrained policy (measured: -60.3 -> -52.7); its rollouts also check step's auto-reset
    (done flags, fresh obs, final_obs)."""
    num_envs, max_steps, iterations = 16, 200, 30
    env = GymnaxAttitudeEnv(make_params("nominal", max_steps=max_steps))
    train, evaluate = purejaxrl_ppo(env, env.default_params, num_envs, num_steps=max_steps,
                                    iterations=iterations, epochs=4)
    initial, trained, (losses, done, fresh, flown) = jax.jit(train)(jax.random.PRNGKey(0))
    assert losses.shape == (iterations,) and bool(jnp.all(jnp.isfinite(losses)))
    # every env's episode ends at the last step of each iteration, then auto-resets
    done = np.asarray(done).reshape(iterations * max_steps, num_envs)
    assert done.dtype == np.bool_
    ends = list(range(max_steps - 1, iterations * max_steps, max_steps))
    assert [np.flatnonzero(done[:, e]).tolist() for e in range(num_envs)] == [ends] * num_envs
    fresh, flown = np.asarray(fresh).reshape(done.shape), np.asarray(flown).reshape(done.shape)
    assert fresh[done].all() and flown.all()
    evaluate = jax.jit(evaluate)
    key = jax.random.PRNGKey(1)  # the same episodes (targets, starts) for both
    before, after = float(evaluate(initial, key)), float(evaluate(trained, key))
    assert after > before + 0.05 * abs(before), (before, after)
