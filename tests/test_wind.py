import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import AttitudeEnv, make_params
from x8jax.wind import GustProfile, WindConfig, step_gust, step_turbulence, turbulence_scales

LEVEL_SIGMAS = {1: (2.08, 0.12), 2: (2.91, 0.17), 3: (5.44, 0.31)}  # environment.md, 600 m


def milspec(level):
    w20 = jnp.asarray([0.0, 25.0, 50.0, 75.0])[level] * 0.3048
    return WindConfig(steady_ned=jnp.zeros(3), gust_ned=jnp.zeros(3), turbulence_w20=w20,
                      turbulence_row=jnp.asarray([0, 3, 4, 6])[level],
                      turbulence_heading=jnp.zeros(()))


@pytest.mark.parametrize("level", [1, 2, 3])
def test_turbulence_scales_at_600_m(level):
    l_u, l_w, s_u, s_w = turbulence_scales(jnp.asarray(600.0), milspec(level))
    assert float(l_u) == pytest.approx(526.0, abs=1.0)
    assert float(l_w) == pytest.approx(526.0, abs=1.0)
    assert float(s_u) == pytest.approx(LEVEL_SIGMAS[level][0], abs=0.01)
    assert float(s_w) == pytest.approx(LEVEL_SIGMAS[level][0], abs=0.01)


def test_turbulence_standard_deviations_at_600_m():
    """Many vmapped filters, run for ~7 time constants: sample std against the Milspec sigmas."""
    n_envs, n_steps, level = 4096, 20000, 3
    config = milspec(level)

    def run(key):
        def one(xi, k):
            return step_turbulence(xi, jax.random.normal(k, (4,)), config, 600.0, 18.0, 2.1,
                                   0.01), None
        return jax.lax.scan(one, jnp.zeros(6), jax.random.split(key, n_steps))[0]

    xi = jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), n_envs))
    std = np.asarray(xi.std(axis=0))
    sigma, sigma_p = LEVEL_SIGMAS[level]
    sampling = 4.0 / np.sqrt(2 * n_envs)  # four standard errors of a sample std
    for channel in (0, 1, 2):  # u, v, w
        assert std[channel] == pytest.approx(sigma, rel=sampling + 0.01)
    assert std[3] == pytest.approx(sigma_p, rel=sampling + 0.01)
    assert 0.0 < std[4] < std[3] and 0.0 < std[5] < std[3]  # q, r: filtered w and v gradients


def test_gust_timing_matches_jsbsim():
    """Start seen before step 500: zero on that frame, nonzero on the next 98 frames, then zero."""
    gust_ned = jnp.array([0.0, 7.0, 0.0])
    profile = GustProfile()

    def one(carry, k):
        running, frames = carry
        running, frames, gust = step_gust(running, frames, k == 500, gust_ned, profile, 0.01)
        return (running, frames), gust

    _, gusts = jax.lax.scan(one, (jnp.asarray(False), jnp.asarray(0)), jnp.arange(700))
    nonzero = np.flatnonzero(np.abs(np.asarray(gusts[:, 1])) > 0)
    np.testing.assert_array_equal(nonzero, np.arange(501, 599))
    assert float(gusts[:, 1].max()) == pytest.approx(7.0)


def test_env_gusts_fire_at_steps_500_and_1500():
    env, params = AttitudeEnv(), make_params("gusts", "moderate")
    _, state = env.reset(jax.random.PRNGKey(3), params)

    def one(s, k):
        _, s, _, _, _, _ = env.step_env(k, s, jnp.zeros(2), params)
        return s, jnp.linalg.norm(s.sim.wind.gust_now_ned)

    _, gust = jax.lax.scan(one, state, jax.random.split(jax.random.PRNGKey(0), 2000))
    nonzero = np.flatnonzero(np.asarray(gust) > 0)  # index i = after step i
    np.testing.assert_array_equal(nonzero, np.r_[np.arange(501, 599), np.arange(1501, 1599)])
    assert float(gust.max()) == pytest.approx(15.0, rel=1e-5)
