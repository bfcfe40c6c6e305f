"""Trim, the linear model, the LQR and oracle MPPI of `x8jax.control` (beyond the paper)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import AttitudeEnv, make_params, rollout_targets, targets_rad
from x8jax.control import linear, lqr, oracle
from x8jax.control.trim import trim, trimmed_state
from x8jax.sim.params import DEG


def test_trim_and_linear_model_in_float64():
    """A climbing turn trims to round-off; (A, B) match central differences of the frame; the
    linear model follows a nonlinear flight of 0.5 s with wobbling commands."""
    with jax.enable_x64(True):
        params = make_params("nominal")

        @jax.jit
        def trim_and_linearize(phi, theta):
            point = trim(params, phi, theta)
            state = trimmed_state(params, point)
            return point, state, linear.linearize(params, state)

        point, state, model = trim_and_linearize(30 * DEG, 10 * DEG)
        assert np.abs(np.asarray(point.residual)).max() < 1e-8
        assert bool(point.feasible(params.x8)) and point.yaw_rate > 0  # a right turn
        assert model.a.dtype == jnp.float64 and model.a.shape == (linear.STATE_SIZE,) * 2

        step = jax.jit(lambda z, u: linear.frame(params, state, z, u))
        h = 1e-6
        a_fd = np.stack([(step(model.z + h * e, model.u) - step(model.z - h * e, model.u))
                         / (2 * h) for e in np.eye(linear.STATE_SIZE)], axis=1)
        b_fd = np.stack([(step(model.z, model.u + h * e) - step(model.z, model.u - h * e))
                         / (2 * h) for e in np.eye(2)], axis=1)
        np.testing.assert_allclose(model.a, a_fd, atol=1e-7)
        np.testing.assert_allclose(model.b, b_fd, atol=1e-7)

        env_step = jax.jit(lambda s, u: AttitudeEnv().step_env(jax.random.PRNGKey(0), s, u,
                                                               params)[1])
        flown, predicted, z_lin = [], [], model.z
        for k in range(50):
            du = 0.05 * jnp.array([np.sin(0.2 * k), np.cos(0.15 * k)])
            state = env_step(state, model.u + du)
            z_lin = model.z_next + model.a @ (z_lin - model.z) + model.b @ du
            flown.append(linear.reduced_state(state))
            predicted.append(z_lin)
        z_true, z_lin = np.stack(flown), np.stack(predicted)
        deviation = np.abs(z_true - np.asarray(model.z)).max(axis=0)
        mismatch = np.abs(z_true - z_lin).max(axis=0)
        assert deviation[:2].min() > 1e-3  # the flight did move the attitude
        # Attitude, rates, alpha and beta within 10 % of how far they moved; the airspeed
        # (about 0.01 m/s moved) within 5e-3 m/s: the model refills the integrator's
        # Adams-Bashforth history, the flight carries it.
        angles = [0, 1, 2, 3, 4, 6, 7]
        assert np.all(mismatch[angles] <= 0.1 * deviation[angles])
        assert mismatch[5] < 5e-3


def test_trim_and_lqr_refuse_bad_settings():
    with pytest.raises(ValueError, match="iterations"):
        trim(make_params("nominal"), 0.0, 0.0, iterations=0)
    with pytest.raises(ValueError, match="roll_grid_deg"):
        lqr.LQRConfig(roll_grid_deg=(10.0, 0.0))
    with pytest.raises(ValueError, match="max_rate_deg_s"):
        lqr.LQRConfig(max_rate_deg_s=0.0)


@pytest.mark.slow  # LQR's flying quality
def test_lqr_stabilises_its_models_and_holds_easy_targets():
    config = lqr.LQRConfig(roll_grid_deg=(-30.0, 0.0, 30.0), pitch_grid_deg=(-20.0, 0.0, 20.0))
    params = make_params("nominal")
    gains = lqr.schedule(config, params)
    _, models = lqr.grid_models(config, params)  # the schedule's models (compiled once)
    assert np.abs(np.linalg.eigvals(np.asarray(models.a))).max() >= 1.0  # open loop: integrals
    # No unstable mode. At the roll -30 deg grid points one mode is neutral: |eigenvalue| 1 to
    # within 2e-15: just above 1 on an AMD EPYC (2026-12-20), below 1 on the Intel Xeon this test
    # was written on. Every other mode is below 0.9995 (measured on the EPYC).
    radius = lqr.closed_loop_radius(models, gains)
    assert radius.max() < 1.0 + 1e-9

    targets = jnp.asarray(targets_rad("easy")[:6])
    traj = jax.jit(lambda g: rollout_targets(lqr.LQR, g, params, targets,
                                             jax.random.PRNGKey(0), 400))(gains)
    settled = np.abs(np.asarray(traj.target - traj.attitude))[:, -100:]
    assert np.all(traj.alive) and settled.max() < 1 * DEG  # every target held within 1 deg


@pytest.mark.slow  # the oracle planner's flying quality
def test_oracle_tracks_the_true_state_and_plans_with_the_tdmpc2_planner():
    """Without wind the oracle's copy of the env state is the true state, and its MPPI (a
    small planner) flies a target better than holding the surfaces at zero."""
    config = oracle.OracleConfig(horizon=5, num_samples=16, num_elites=4, iterations=1,
                                 resync=False)
    env_params = make_params("nominal").replace(
        target_low=jnp.array([20.0, 10.0]) * DEG, target_high=jnp.array([20.0, 10.0]) * DEG)
    params = oracle.oracle_params(config, make_params("nominal"))
    policy = oracle.oracle_policy(config)
    env = AttitudeEnv()

    @jax.jit
    def fly(key, use_policy):
        obs, state = env.reset(key, env_params)
        memory = policy.init(key)

        def one(carry, k):
            obs, state, memory = carry
            action, memory = policy.act(params, memory, obs, k)
            action = jnp.where(use_policy, action, 0.0)
            obs, state, reward, *_ = env.step_env(k, state, action, env_params)
            gap = jnp.abs(memory.shadow.sim.body.rates - state.sim.body.rates).max()
            return (obs, state, memory), (reward, jnp.where(use_policy, gap, 0.0))

        _, (rewards, gaps) = jax.lax.scan(one, (obs, state, memory), jax.random.split(key, 100))
        return rewards.sum(), gaps.max()

    planned, gap = fly(jax.random.PRNGKey(3), True)
    held, _ = fly(jax.random.PRNGKey(3), False)
    assert float(gap) < 1e-5
    assert float(planned) > float(held)
