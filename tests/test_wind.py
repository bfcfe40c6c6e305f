import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import AttitudeEnv, make_params
from x8jax.sim.wind import (GustProfile, WindConfig, dryden_filters, stationary_covariance,
                        stationary_turbulence, step_gust, step_turbulence, turbulence_scales)

LEVEL_SIGMAS = {1: (2.08, 0.12), 2: (2.91, 0.17), 3: (5.44, 0.31)}  # environment.md, 600 m


def milspec(level):
    w20 = jnp.asarray([0.0, 25.0, 50.0, 75.0])[level] * 0.3048
    return WindConfig(steady_ned=jnp.zeros(3), gust_ned=jnp.zeros((2, 3)), turbulence_w20=w20,
                      turbulence_row=jnp.asarray([0, 3, 4, 6])[level],
                      turbulence_heading=jnp.zeros(()))


@pytest.mark.parametrize("level", [1, 2, 3])
def test_turbulence_scales_at_600_m(level):
    l_u, l_w, s_u, s_w = turbulence_scales(jnp.asarray(600.0), milspec(level))
    assert float(l_u) == pytest.approx(526.0, abs=1.0)
    assert float(l_w) == pytest.approx(526.0, abs=1.0)
    assert float(s_u) == pytest.approx(LEVEL_SIGMAS[level][0], abs=0.01)
    assert float(s_w) == pytest.approx(LEVEL_SIGMAS[level][0], abs=0.01)


ALTITUDE, AIRSPEED, SPAN, DT = 600.0, 18.0, 2.1, 0.01
N_CHAINS = 4096


@pytest.fixture(scope="module")
def long_run():
    """Severe turbulence filters started at zero and run 100 s, vmapped over independent
    chains: samples of the filters' developed state. The slowest filter, u's, has a time
    constant of L_u / V = 526 / 18 = 29 s, so what is left of the zero start's variance deficit,
    exp(-2 x 100 / 29) = 0.1 %, is far below the tests' sampling tolerances (11 % at 4096
    chains)."""
    config = milspec(3)

    def run(key):
        def one(xi, k):
            return step_turbulence(xi, jax.random.normal(k, (4,)), config, ALTITUDE, AIRSPEED,
                                   SPAN, DT), None
        return jax.lax.scan(one, jnp.zeros(6), jax.random.split(key, 10_000))[0]

    xi = jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), N_CHAINS))
    return config, np.asarray(xi, np.float64)


def stationary_samples(config, key):
    normals = jax.random.normal(key, (N_CHAINS, 6))
    draw = lambda n: stationary_turbulence(n, config, ALTITUDE, AIRSPEED, SPAN, DT)
    return np.asarray(jax.jit(jax.vmap(draw))(normals), np.float64)


def test_turbulence_standard_deviations_at_600_m(long_run):
    """Developed filters' sample std against the Milspec sigmas of the reference."""
    _, xi = long_run
    std = xi.std(axis=0)
    sigma, sigma_p = LEVEL_SIGMAS[3]
    sampling = 4.0 / np.sqrt(2 * N_CHAINS)  # four standard errors of a sample std
    for channel in (0, 1, 2):  # u, v, w
        assert std[channel] == pytest.approx(sigma, rel=sampling + 0.01)
    assert std[3] == pytest.approx(sigma_p, rel=sampling + 0.01)
    assert 0.0 < std[4] < std[3] and 0.0 < std[5] < std[3]  # q, r: filtered w and v gradients


def test_stationary_start_matches_a_long_zero_start_run(long_run):
    """Per channel (and for the correlated pairs v-r and w-q), the closed-form stationary
    covariance and the stationary draw agree with filters that ran from zero for 200 s."""
    config, developed = long_run
    drawn = stationary_samples(config, jax.random.PRNGKey(1))
    cov = np.asarray(stationary_covariance(
        dryden_filters(config, ALTITUDE, AIRSPEED, SPAN, DT)), np.float64)
    tolerance = 5.0 * np.sqrt(2.0 / N_CHAINS)  # five standard errors of a sample variance
    for samples in (developed, drawn):
        variance = samples.var(axis=0)
        np.testing.assert_allclose(variance, np.diag(cov), rtol=tolerance)
        for a, b in ((1, 5), (2, 4)):  # v with r, w with q
            correlation = np.corrcoef(samples[:, a], samples[:, b])[0, 1]
            expected = cov[a, b] / np.sqrt(cov[a, a] * cov[b, b])
            assert correlation == pytest.approx(expected, abs=4.0 / np.sqrt(N_CHAINS))
    # the pairs really correlate: independent channels would fail the checks above
    assert abs(cov[2, 4]) > 0.08 * np.sqrt(cov[2, 2] * cov[4, 4])


def test_stationary_state_stays_stationary():
    """One filter step maps the stationary covariance onto itself (the Lyapunov equation),
    checked in float64 with the filters' own step applied to the covariance's columns."""
    with jax.enable_x64(True):
        config = milspec(2)
        cov = np.asarray(jax.jit(lambda: stationary_covariance(
            dryden_filters(config, ALTITUDE, AIRSPEED, SPAN, DT)))())
        step = lambda xi, n: step_turbulence(xi, n, config, ALTITUDE, AIRSPEED, SPAN, DT)
        a, b = (np.asarray(x) for x in jax.jit(jax.jacfwd(step, argnums=(0, 1)))(
            jnp.zeros(6), jnp.zeros(4)))
        np.testing.assert_allclose(a @ cov @ a.T + b @ b.T, cov, rtol=1e-9, atol=1e-15)


def test_stationary_draw_is_zero_without_turbulence_or_airspeed():
    normals = jnp.ones(6)
    off = stationary_turbulence(normals, milspec(0), ALTITUDE, AIRSPEED, SPAN, DT)
    still = stationary_turbulence(normals, milspec(3), ALTITUDE, 0.0, SPAN, DT)
    np.testing.assert_array_equal(np.asarray(off), np.zeros(6))
    np.testing.assert_array_equal(np.asarray(still), np.zeros(6))


@pytest.mark.parametrize("start", ["stationary", "zero"])
def test_env_turbulence_start(start):
    """Episodes start with developed filters (stationary) or at zero, as asked."""
    env = AttitudeEnv()
    params = make_params("turbulence", "severe", turbulence_start=start)
    reset = jax.jit(jax.vmap(lambda k: env.reset(k, params)[1].sim.wind.turbulence))
    xi = np.asarray(reset(jax.random.split(jax.random.PRNGKey(0), 512)))
    if start == "zero":
        np.testing.assert_array_equal(xi, 0.0)
    else:
        assert xi[:, 0].std() == pytest.approx(LEVEL_SIGMAS[3][0], rel=0.2)
        assert np.all(np.isfinite(xi))


def test_unknown_turbulence_start_is_refused():
    with pytest.raises(ValueError, match="turbulence_start.*stationary"):
        make_params("turbulence", "light", turbulence_start="warm")
    params = make_params("turbulence", "light")
    bad = params.replace(wind=params.wind.replace(turbulence_start="warm"))
    with pytest.raises(ValueError, match="'warm'"):
        AttitudeEnv().reset(jax.random.PRNGKey(0), bad)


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


def test_each_gust_draws_its_own_direction():
    """The two gusts of an episode blow in independent cube-rule directions: across episodes
    the correlation of their components is near zero, and they are never the same vector."""
    env, params = AttitudeEnv(), make_params("gusts", "moderate")
    config = jax.jit(jax.vmap(lambda k: env.reset(k, params)[1].wind_config))(
        jax.random.split(jax.random.PRNGKey(0), 4096))
    first, second = np.asarray(config.gust_ned[:, 0]), np.asarray(config.gust_ned[:, 1])
    np.testing.assert_allclose(np.linalg.norm(first, axis=1), 15.0, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(second, axis=1), 15.0, rtol=1e-5)
    assert np.all(np.abs(first - second).max(axis=1) > 1e-3)
    for axis in range(3):
        assert abs(np.corrcoef(first[:, axis], second[:, axis])[0, 1]) < 4.0 / np.sqrt(4096)
    fixed = make_params("gusts", "moderate", gust_direction=(0.0, 1.0, 0.0))
    both = env.reset(jax.random.PRNGKey(1), fixed)[1].wind_config.gust_ned
    np.testing.assert_allclose(np.asarray(both), [[0.0, 15.0, 0.0]] * 2, atol=1e-5)


def test_second_gust_blows_its_own_direction_in_flight():
    """The gust wind of steps 501-598 points along the first gust's vector, that of 1501-1598
    along the second's."""
    env, params = AttitudeEnv(), make_params("gusts", "severe")
    _, state = env.reset(jax.random.PRNGKey(5), params)
    peaks = np.asarray(state.wind_config.gust_ned)

    def one(s, k):
        _, s, _, _, _, _ = env.step_env(k, s, jnp.zeros(2), params)
        return s, s.sim.wind.gust_now_ned

    _, gust = jax.lax.scan(one, state, jax.random.split(jax.random.PRNGKey(0), 2000))
    gust = np.asarray(gust)
    for index, step in enumerate((550, 1550)):  # mid-gust: the peak itself
        np.testing.assert_allclose(gust[step], peaks[index], rtol=1e-5, atol=1e-5)


def test_a_stale_switch_or_unknown_choice_is_refused():
    """A wind replaced after make_params derived the switches would silently fly no
    turbulence: refused, as are unknown simulator choices."""
    stale = make_params("nominal").replace(wind=make_params("turbulence", "severe").wind)
    with pytest.raises(ValueError, match="turbulence is False.*stale"):
        AttitudeEnv().reset(jax.random.PRNGKey(0), stale)
    with pytest.raises(ValueError, match="gusts is False"):
        make_params("gusts", "light", gusts=False)
    with pytest.raises(ValueError, match="'indicated'.*relative"):
        make_params("turbulence", "light", turbulence_airspeed="indicated")


@pytest.mark.parametrize("mode", ["true", "relative"])
def test_turbulence_filters_scale_with_the_chosen_airspeed(mode):
    """"true": the previous frame's true airspeed (JSBSim 1.1.13); "relative": the new frame's
    speed relative to the steady wind and gust (JSBSim 1.3)."""
    env = AttitudeEnv()
    params = make_params("turbulence", "severe", turbulence_airspeed=mode)
    _, state = env.reset(jax.random.PRNGKey(0), params)
    for k in jax.random.split(jax.random.PRNGKey(1), 30):  # let turbulence build up
        _, state, _, _, _, _ = env.step_env(k, state, jnp.zeros(2), params)
    normals = jnp.array([0.3, -1.2, 0.8, 0.5])
    _, after, _, _, _, _ = env.step_env(jax.random.PRNGKey(2), state, jnp.zeros(2), params,
                                        normals)
    true_airspeed = state.sim.air.airspeed
    relative = jnp.linalg.norm(after.sim.body.velocity - state.wind_config.steady_ned)
    expected = {"true": true_airspeed, "relative": relative}[mode]
    other = {"true": relative, "relative": true_airspeed}[mode]
    step = lambda v: step_turbulence(state.sim.wind.turbulence, normals, state.wind_config,
                                     -after.sim.body.position[2], v, params.x8.span, params.dt)
    np.testing.assert_allclose(np.asarray(after.sim.wind.turbulence), np.asarray(step(expected)),
                               rtol=1e-5, atol=1e-6)
    assert abs(float(true_airspeed - relative)) > 0.05  # the two speeds really differ here
    assert not np.allclose(np.asarray(step(other)), np.asarray(step(expected)), rtol=1e-6)
