import functools
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import AttitudeEnv, PID, PIDGains, make_params, rollout
from x8jax.task.env import OBS_NAMES
from x8jax.task.obs_transforms import mirror_action, mirror_obs, scale_obs
from x8jax.sim.params import DEG
from x8jax.task.scenarios import AVP_CLIPS, fixed_target

ENV = AttitudeEnv()


@functools.partial(jax.jit, static_argnums=(2, 3))
def random_rollout(params, key, n_envs, n_steps):
    """Random actions through the auto-resetting step, vmapped; returns stacked outputs. One
    compilation serves every call with the same sizes and kind of parameters."""
    def run(key):
        k0, k1 = jax.random.split(key)
        obs, state = ENV.reset(k0, params)

        def one(s, k):
            ka, ks = jax.random.split(k)
            a = jax.random.uniform(ka, (2,), minval=-1.0, maxval=1.0)
            obs, s, r, term, trunc, info = ENV.step(ks, s, a, params)
            return s, (obs, r, trunc, info)

        return jax.lax.scan(one, state, jax.random.split(k1, n_steps))[1]

    return jax.vmap(run)(jax.random.split(key, n_envs))


def test_reset_observation_layout():
    params = make_params("nominal")
    obs, state = ENV.reset(jax.random.PRNGKey(0), params)
    assert obs.shape == (14,) and obs.dtype == jnp.float32 and len(OBS_NAMES) == 14
    assert float(obs[2]) == pytest.approx(16.97 * 3.6, rel=1e-5)  # km/h
    np.testing.assert_array_equal(obs[6:8], 0.0)  # first errors are relative to (0, 0)
    np.testing.assert_array_equal(obs[10:14], 0.0)
    target = np.asarray(state.target) / DEG
    assert abs(target[0]) <= 60 and abs(target[1]) <= 30


def test_step_observation_errors_integrals_and_reward():
    params = fixed_target(make_params("nominal"), jnp.array([0.3, -0.1]))
    obs, state = ENV.reset(jax.random.PRNGKey(0), params)
    obs, state, reward, terminated, truncated, info = ENV.step_env(
        jax.random.PRNGKey(1), state, jnp.array([0.5, 2.0]), params)
    np.testing.assert_allclose(obs[6:8], jnp.array([0.3, -0.1]) - obs[0:2], atol=1e-7)
    np.testing.assert_allclose(obs[12:14], obs[6:8] * 0.01, atol=1e-8)
    np.testing.assert_array_equal(obs[10:12], [0.5, 1.0])  # the action, clipped
    expected = -(min(abs(0.3 - obs[0]) / 3.3, 0.5) + min(abs(-0.1 - obs[1]) / 2.25, 0.5))
    assert float(reward) == pytest.approx(float(expected), rel=1e-6)
    assert not bool(terminated) and not bool(truncated)
    assert info["surfaces"].shape == (2,)


def test_avp_reward_penalises_action_change():
    params = fixed_target(make_params("nominal", reward="avp"), jnp.zeros(2))
    _, state = ENV.reset(jax.random.PRNGKey(0), params)
    base = ENV.reward(state, jnp.zeros(2), params)
    jump = ENV.reward(state, jnp.array([1.0, -1.0]), params)
    assert float(base - jump) == pytest.approx(min(1.0 / 2.0, AVP_CLIPS[2]))


def test_truncation_and_auto_reset_keep_final_observation():
    params = make_params("nominal", max_steps=5)
    obs, state = ENV.reset(jax.random.PRNGKey(0), params)
    for i in range(5):
        obs, state, _, _, truncated, info = ENV.step(jax.random.PRNGKey(i), state,
                                                     jnp.array([0.3, 0.1]), params)
    assert bool(truncated)
    assert int(state.time_step) == 0  # a fresh episode
    np.testing.assert_array_equal(obs[10:14], 0.0)  # the reset observation
    assert float(info["final_obs"][10]) == pytest.approx(0.3)  # the finished episode's last one


def test_out_of_bounds_state_truncates():
    params = make_params("nominal")
    _, state = ENV.reset(jax.random.PRNGKey(0), params)
    spun = state.replace(sim=state.sim.replace(
        body=state.sim.body.replace(rates=jnp.array([0.0, 0.0, 40.0]))))
    assert bool(ENV.out_of_bounds(spun, params))
    assert not bool(ENV.out_of_bounds(state, params))


def test_severe_wind_random_actions_stay_finite_and_in_bounds():
    params = make_params("turbulence", "severe", gust_peak=jnp.array([23.0, 23.0]), gusts=True)
    obs, rewards, truncated, info = random_rollout(params, jax.random.PRNGKey(0), 32, 2000)
    assert bool(jnp.all(jnp.isfinite(obs))) and bool(jnp.all(jnp.isfinite(rewards)))
    assert not bool(info["out_of_bounds"].any())
    assert int(truncated.sum()) == 32  # each env truncated once, at step 2000
    assert float(rewards.min()) >= -1.0 and float(rewards.max()) <= 0.0


def test_same_key_same_trajectory_and_different_key_differs():
    params = make_params("turbulence", "moderate")
    a = random_rollout(params, jax.random.PRNGKey(7), 2, 300)[0]
    b = random_rollout(params, jax.random.PRNGKey(7), 2, 300)[0]
    c = random_rollout(params, jax.random.PRNGKey(8), 2, 300)[0]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_step_draws_its_turbulence_noise_from_the_first_key_of_split():
    """`step` takes its noise key as ``fold_in(key, 0)``: under JAX's default threefry the key
    ``split(key)[0]`` gives, which 0.2.0 took, so every turbulent trajectory keeps its bits."""
    params = make_params("turbulence", "severe")
    _, start = ENV.reset(jax.random.PRNGKey(0), params)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (20, 2), minval=-1, maxval=1)
    step_keys = jax.random.split(jax.random.PRNGKey(2), 20)

    def fly(step):
        def one(state, inputs):
            key, action = inputs
            return step(key, state, action)[1], None
        return jax.jit(lambda: jax.lax.scan(one, start, (step_keys, actions))[0])()

    stepped = fly(lambda key, state, action: ENV.step(key, state, action, params))
    by_split = fly(lambda key, state, action: ENV.step_env(jax.random.split(key)[0], state,
                                                           action, params))
    assert float(jnp.abs(stepped.sim.wind.turbulence).max()) > 0.1  # the noise moved the filters
    for a, b in zip(jax.tree.leaves(stepped), jax.tree.leaves(by_split)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)


def test_vmap_over_environments_equals_single_runs():
    params = make_params("gusts", "light")
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    batched = jax.jit(jax.vmap(ENV.reset, in_axes=(0, None)))(keys, params)[0]
    reset = jax.jit(ENV.reset)
    single = jnp.stack([reset(k, params)[0] for k in keys])
    np.testing.assert_allclose(batched, single, rtol=1e-6)


def test_pid_reduces_tracking_error():
    params = make_params("nominal")
    target = jnp.array([20.0, 10.0]) * DEG
    traj = rollout(PID, PIDGains(), fixed_target(params, target), jax.random.PRNGKey(0), 500)
    err = jnp.abs(traj.target - traj.attitude)
    assert float(err[0].max()) > 0.15
    assert float(err[-100:].max()) < 0.1 * float(err[0].max())


def test_float64_mode_runs():
    code = ("import jax, jax.numpy as jnp; from x8jax import AttitudeEnv, make_params;"
            "env=AttitudeEnv(); p=make_params('turbulence','light');"
            "o,s=env.reset(jax.random.PRNGKey(0),p);"
            "o,s,r,_,_,_=env.step(jax.random.PRNGKey(1),s,jnp.array([0.1,0.2]),p);"
            "assert o.dtype==jnp.float64 and s.sim.body.velocity.dtype==jnp.float64, o.dtype;"
            "assert bool(jnp.all(jnp.isfinite(o))); print('ok')")
    env = {**os.environ, "JAX_ENABLE_X64": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")


def test_make_params_errors_name_what_exists():
    with pytest.raises(ValueError, match="turbulence_mix"):
        make_params("storm")
    with pytest.raises(ValueError, match="severe"):
        make_params("gusts", "extreme")
    with pytest.raises(ValueError, match="gust_peak"):
        make_params("gusts", "light", gust_speed=3.0)
    with pytest.raises(ValueError, match="draws its level"):
        make_params("gusts_mix", "light")


def test_a_nonfinite_action_truncates_without_poisoning_the_airframe():
    env, params = AttitudeEnv(), make_params("turbulence", "moderate")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    _, state, _, _, _, _ = env.step_env(jax.random.PRNGKey(1), state, jnp.array([0.3, -0.2]),
                                        params)
    obs, after, reward, _, truncated, info = env.step_env(
        jax.random.PRNGKey(2), state, jnp.array([jnp.nan, 0.1]), params)
    assert bool(truncated) and bool(info["out_of_bounds"]) and bool(info["nonfinite_action"])
    np.testing.assert_array_equal(np.asarray(after.last_action), np.asarray(state.last_action))
    assert float(state.last_action[0]) == pytest.approx(0.3)  # the action before is held
    assert np.all(np.isfinite(np.asarray(obs))) and np.isfinite(float(reward))
    leaves = jax.tree.leaves(after.sim)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    _, _, _, _, fine, info = env.step_env(jax.random.PRNGKey(3), after, jnp.zeros(2), params)
    assert not bool(info["nonfinite_action"]) and not bool(fine)


def test_bad_actions_and_settings_are_clear_errors():
    env, params = AttitudeEnv(), make_params("nominal")
    _, state = env.reset(jax.random.PRNGKey(0), params)
    with pytest.raises(ValueError, match=r"shape \(2,\).*got \(3,\)"):
        env.step_env(jax.random.PRNGKey(1), state, jnp.zeros(3), params)
    for name, value in (("initial_airspeed", -5.0), ("dt", 0.0), ("max_steps", 0)):
        with pytest.raises(ValueError, match=f"{name} must be positive, got {value}"):
            make_params("nominal", **{name: value})


def test_derivatives_through_the_rows_auto_reset_equal_those_through_select():
    """Reverse and forward mode pass `step`'s rows auto-reset (whose while loop reverse mode
    cannot enter): a finished row's fresh episode is a constant, so the derivatives of the
    observation and reward with respect to the actions equal select's, on a step where half the
    rows finish."""
    params = make_params("turbulence", "light", max_steps=4)
    keys = jax.random.split(jax.random.PRNGKey(3), 8)
    weights = jax.random.normal(jax.random.PRNGKey(4), (8, 14))
    actions = jnp.full((8, 2), 0.2)

    def derivatives(env):
        _, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
        state = state.replace(time_step=jnp.arange(8, dtype=jnp.int32) % 2 + 2)  # odd rows end

        def objective(actions):
            obs, _, reward, _, truncated, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                keys, state, actions, params)
            return jnp.sum(weights * obs) + jnp.sum(reward), truncated

        (_, truncated), grad = jax.value_and_grad(objective, has_aux=True)(actions)
        tangent = jax.jvp(lambda a: objective(a)[0], (actions,), (weights[:, :2],))[1]
        return truncated, grad, tangent

    truncated, grad_rows, tangent_rows = map(np.asarray, jax.jit(
        lambda: derivatives(AttitudeEnv("rows")))())
    _, grad_select, tangent_select = map(np.asarray, jax.jit(
        lambda: derivatives(AttitudeEnv("select")))())
    np.testing.assert_array_equal(truncated, np.arange(8) % 2 == 1)
    assert np.all(np.abs(grad_select[~truncated]) > 0)  # running rows carry a gradient
    np.testing.assert_allclose(grad_rows, grad_select, rtol=1e-4, atol=1e-6)
    assert float(tangent_rows) == pytest.approx(float(tangent_select), rel=1e-4)


def test_auto_reset_of_the_finished_rows_only_gives_each_row_its_own_reset_at_any_batch():
    """The default ``auto_reset="rows"`` resets only the rows whose episode ended (unbatched a
    cond, under vmap the finished rows in blocks); a row of a batch of 64 follows the trajectory
    it follows alone, and each new episode is ``reset(fold_in(key, 1))``, as ``"select"`` gives.
    The test draws it as ``reset(split(key)[1])``, the same key under JAX's default threefry."""
    env, batch, steps = AttitudeEnv(), 64, 24
    assert env.auto_reset == "rows"
    params = make_params("turbulence_mix", max_steps=7)
    starts = jax.random.split(jax.random.PRNGKey(0), batch)
    step_keys = jax.random.split(jax.random.PRNGKey(1), (steps, batch))
    actions = jax.random.uniform(jax.random.PRNGKey(2), (steps, batch, 2), minval=-1, maxval=1)

    def fly(start, keys, actions, offset):
        _, state = env.reset(start, params)
        state = state.replace(time_step=offset)  # staggered ends; rows with one offset end together

        def one(state, inputs):
            obs, state, _, _, truncated, _ = env.step(inputs[0], state, inputs[1], params)
            return state, (obs, state.target, truncated)
        return jax.lax.scan(one, state, (keys, actions))[1]

    offsets = jnp.arange(batch, dtype=jnp.int32) % 7
    batched = jax.jit(jax.vmap(fly, in_axes=(0, 1, 1, 0)))(starts, step_keys, actions, offsets)
    single = jax.jit(fly)
    for row in (0, 5):
        alone = single(starts[row], step_keys[:, row], actions[:, row], offsets[row])
        for a, b in zip(alone, batched):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b[row]), rtol=1e-5, atol=1e-5)
    obs, targets, truncated = (np.asarray(x) for x in batched)  # (row, step, ...)
    assert truncated.sum(axis=1).min() >= 3  # every row reset at least three times
    rows, ended = np.nonzero(truncated)
    resets = jax.jit(jax.vmap(lambda k: ENV.reset(jax.random.split(k)[1], params)))(
        step_keys[ended, rows])
    np.testing.assert_allclose(targets[rows, ended], resets[1].target, rtol=1e-6)
    np.testing.assert_allclose(obs[rows, ended], resets[0], rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match="unknown auto_reset 'some'.*'rows'"):
        AttitudeEnv("some")


def test_turbulence_normals_are_the_keys_standard_normals_bit_for_bit():
    """`draw_turbulence_normals` only changes how XLA fuses the draw, not what it draws."""
    from x8jax.task.env import draw_turbulence_normals

    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    ours = jax.jit(jax.vmap(lambda k: draw_turbulence_normals(k, jnp.float32)))(keys)
    plain = jax.jit(jax.vmap(lambda k: jax.random.normal(k, (4,), jnp.float32)))(keys)
    np.testing.assert_array_equal(np.asarray(ours), np.asarray(plain))


def test_the_mirrored_flight_gives_the_mirrored_observations_and_the_same_rewards():
    """The X8 and the task are left-right symmetric (what SAC's ``mirror_augment`` relies on):
    flying the target (-phi_ref, theta_ref) with the aileron commands negated gives
    `mirror_obs` of every observation and the same rewards, here bit for bit through a flight
    that rolls past 90 deg and pulls both surfaces hard, with the AVP reward's action term on.
    A mirror that missed an entry or negated a wrong one would fail; so would an asymmetric
    airframe (a roll moment at zero aileron)."""
    actions = jnp.clip(0.08 * jnp.cumsum(jax.random.uniform(
        jax.random.PRNGKey(3), (400, 2), minval=-1.0, maxval=1.0), axis=0), -1.0, 1.0)

    task = make_params("nominal", reward="avp")

    def fly(target, actions):
        params = fixed_target(task, target)
        obs, state = ENV.reset(jax.random.PRNGKey(0), params)

        def one(state, action):
            obs, state, reward, *_ = ENV.step_env(jax.random.PRNGKey(1), state, action, params)
            return state, (obs, reward)
        return obs, jax.lax.scan(one, state, actions)[1]

    start, (obs, rewards) = jax.jit(fly)(jnp.array([0.9, -0.4]), actions)
    start_m, (obs_m, rewards_m) = jax.jit(fly)(jnp.array([-0.9, -0.4]), mirror_action(actions))
    assert np.abs(np.asarray(obs[:, 0])).max() > np.pi / 2  # a hard flight, not a gentle one
    np.testing.assert_array_equal(mirror_obs(start), start_m)
    np.testing.assert_array_equal(mirror_obs(obs), obs_m)
    np.testing.assert_array_equal(rewards, rewards_m)
    assert np.abs(np.asarray(obs[:, [3, 5, 9]])).max(axis=0).min() > 0.01  # p, r, beta move


def test_the_mirror_is_its_own_inverse_and_commutes_with_the_scaling():
    obs = jax.random.normal(jax.random.PRNGKey(0), (5, 14)) + jnp.arange(14.0)
    np.testing.assert_array_equal(mirror_obs(mirror_obs(obs)), obs)
    np.testing.assert_allclose(mirror_obs(scale_obs(obs)), scale_obs(mirror_obs(obs)),
                               rtol=1e-6)
    negated = [name for name, a, b in zip(OBS_NAMES, np.asarray(obs[0]),
                                          np.asarray(mirror_obs(obs)[0])) if a != b]
    assert negated == ["phi", "p", "r", "err_phi", "beta", "last_aileron", "int_err_phi"]
    np.testing.assert_array_equal(mirror_action(jnp.array([0.25, -0.75])), [-0.25, -0.75])


def test_edge_targets_draw_that_fraction_in_the_hard_class_and_leave_fixed_targets():
    params = make_params("nominal")
    keys = jax.random.split(jax.random.PRNGKey(3), 400)
    draw = lambda env, p: np.degrees(np.asarray(jax.vmap(
        lambda k: env.draw_target(k, p, jnp.float32))(keys)))
    edge = draw(AttitudeEnv(edge_targets=1.0), params)
    assert (np.abs(edge) >= (45.0 - 1e-4, 25.0 - 1e-4)).all()
    assert (np.abs(edge) <= (60.0 + 1e-4, 30.0 + 1e-4)).all()
    assert (edge > 0).mean(axis=0).min() > 0.4 and (edge < 0).mean(axis=0).min() > 0.4
    uniform = draw(AttitudeEnv(), params)  # the paper's U(range), bit for bit with 0.0
    np.testing.assert_array_equal(draw(AttitudeEnv(edge_targets=0.0), params), uniform)
    quarter = draw(AttitudeEnv(edge_targets=0.25), params)
    replaced = (quarter != uniform).any(axis=1)
    assert 0.18 < replaced.mean() < 0.32
    assert (np.abs(quarter[replaced]) >= (45.0 - 1e-4, 25.0 - 1e-4)).all()
    fixed = fixed_target(params, jnp.array([0.2, -0.1]))  # evaluation's targets stay
    np.testing.assert_allclose(draw(AttitudeEnv(edge_targets=1.0), fixed),
                               np.degrees(np.tile([0.2, -0.1], (400, 1))), rtol=1e-6)
    _, state = AttitudeEnv(edge_targets=1.0).reset(keys[0], params)  # reset draws there
    assert (np.abs(np.degrees(np.asarray(state.target))) >= (45.0 - 1e-4, 25.0 - 1e-4)).all()
    with pytest.raises(ValueError, match="edge_targets must be a fraction in \\[0, 1\\], got 1.5"):
        AttitudeEnv(edge_targets=1.5)
