"""Airframe randomisation (ours): factor draws, `perturb`, the env's switch and reset stream,
the PID on the extreme airframes, the scenarios' errors, float64."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import PID, AttitudeEnv, PIDGains, make_params

from x8jax.sim import airframes, simulator
from x8jax.task.env import draw_airframe
from x8jax.sim.params import DEG, x8_params
from x8jax.task.scenarios import fixed_target

ENV = AttitudeEnv()
TARGET = jnp.array([30.0, 15.0]) * DEG


def leaves_equal(a, b) -> bool:
    """Every leaf equal, ``b``'s in ``a``'s dtype (a perturbed float field is an array)."""
    return all(np.array_equal(np.asarray(x), np.asarray(y, np.asarray(x).dtype))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_draws_stay_within_their_bounds_and_cover_both_sides():
    for scale in (0.5, 1.5):
        draws = np.asarray(jax.jit(jax.vmap(lambda k: airframes.draw_factors(k, scale)))(
            jax.random.split(jax.random.PRNGKey(0), 2000)))
        low, high = airframes.factor_bounds(scale)
        assert draws.shape == (2000, airframes.SIZE) == (2000, len(airframes.RANGES))
        assert np.all(draws >= low - 1e-6) and np.all(draws <= high + 1e-6)
        width = high - 1.0
        assert np.all(draws.min(axis=0) < 1.0 - 0.95 * width)
        assert np.all(draws.max(axis=0) > 1.0 + 0.95 * width)
    np.testing.assert_array_equal(airframes.draw_factors(jax.random.PRNGKey(1), 0.0), 1.0)


@pytest.mark.parametrize("variant", ["icinco", "gryte"])
def test_perturb_of_ones_is_the_identity(variant):
    x8 = x8_params(variant)
    assert leaves_equal(airframes.perturb(x8, jnp.ones(airframes.SIZE)), x8)


def test_perturb_scales_exactly_the_named_fields_and_keeps_the_inertia_definite():
    x8 = x8_params()
    factors = 1.0 + 0.01 * jnp.arange(1, airframes.SIZE + 1, dtype=jnp.float32)
    f = dict(zip(airframes.RANGES, np.asarray(factors)))
    out = jax.jit(airframes.perturb)(x8, factors)
    scaled = {other: name for name, others in airframes.CLOSED_FORM.items() for other in others}
    for field in dataclasses.fields(x8):
        old, new = np.asarray(getattr(x8, field.name)), np.asarray(getattr(out, field.name))
        if field.name in airframes.TABLES:
            np.testing.assert_array_equal(new[0], old[0])
            np.testing.assert_allclose(new[1], old[1] * f[field.name], rtol=1e-6)
        elif field.name in airframes.RANGES or field.name in scaled:
            factor = f[scaled.get(field.name, field.name)]
            np.testing.assert_allclose(new, old * factor, rtol=1e-6, err_msg=field.name)
            assert factor != 1.0
        elif field.name == "j13":
            np.testing.assert_allclose(new, old * np.sqrt(f["ixx"] * f["izz"]), rtol=1e-6)
        else:
            assert np.array_equal(new, old.astype(new.dtype)), field.name
    # ixx and izz 15 % low with j13 kept would be indefinite; the congruence is not.
    low = jnp.ones(airframes.SIZE).at[1].set(0.85).at[3].set(0.85)
    assert np.linalg.eigvalsh(np.asarray(x8.replace(ixx=0.85 * x8.ixx, izz=0.85 * x8.izz)
                                         .inertia)).min() < 0
    inertia = np.asarray(airframes.perturb(x8, low).inertia, np.float64)
    assert np.linalg.eigvalsh(inertia).min() > 0
    np.testing.assert_allclose(np.linalg.det(inertia),
                               0.85**2 * np.linalg.det(np.asarray(x8.inertia, np.float64)),
                               rtol=1e-5)


ACTION = jnp.array([0.3, -0.2])
reset = jax.jit(ENV.reset)  # settings as arguments: one compiled program per static choice


@jax.jit
def run(params, state, key):
    """Observations and the final state of 20 auto-resetting steps of one action from ``state``,
    and the step keys."""
    keys = jax.random.split(key, 20)

    def one(state, k):
        obs, state, *_ = ENV.step(k, state, ACTION, params)
        return state, obs

    state, history = jax.lax.scan(one, state, keys)
    return history, state, keys


@pytest.mark.slow  # flies two programs for bits
def test_switch_off_flies_the_nominal_airframe_bit_for_bit_and_ignores_the_factors():
    nominal, off = make_params("nominal"), make_params("airframes", "off")
    assert not off.randomize_airframe and leaves_equal(nominal, off)
    key = jax.random.PRNGKey(3)
    (obs_a, a), (obs_b, b) = reset(key, nominal), reset(key, off)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(run(nominal, a, key)[0], run(off, b, key)[0])
    np.testing.assert_array_equal(a.airframe, 1.0)
    # With the switch off, step flies params.x8 whatever factors the state holds.
    moved = a.replace(airframe=jnp.full(airframes.SIZE, 1.2))
    np.testing.assert_array_equal(run(nominal, a, key)[0], run(nominal, moved, key)[0])
    on = nominal.replace(randomize_airframe=True)
    assert np.abs(np.asarray(run(on, a, key)[0] - run(on, moved, key)[0])).max() > 1e-3


def test_randomised_resets_draw_per_key_and_leave_the_other_draws_unchanged():
    params = make_params("airframes", "moderate", max_steps=8)
    assert params.randomize_airframe and params.airframe_scale == 1.0
    fixed = fixed_target(params, TARGET)  # no wind, one target: only the airframe differs
    keys = jax.random.PRNGKey(0), jax.random.PRNGKey(1)
    (_, s0), (_, s1), (_, again) = (reset(k, fixed) for k in (*keys, keys[0]))
    assert not np.allclose(s0.airframe, s1.airframe) and not np.allclose(s0.airframe, 1.0)
    np.testing.assert_array_equal(s0.airframe, again.airframe)
    (obs0, end, step_keys), (obs1, _, _) = run(fixed, s0, keys[0]), run(fixed, s1, keys[0])
    np.testing.assert_array_equal(obs0, run(fixed, again, keys[0])[0])
    assert np.abs(np.asarray(obs0[:8] - obs1[:8])).max() > 1e-3
    # Each auto-reset draws the new episode's airframe from its reset key (the last at step 16).
    redrawn = draw_airframe(jax.random.split(step_keys[15])[1], params, jnp.float32)
    np.testing.assert_array_equal(end.airframe, redrawn)
    assert not np.allclose(end.airframe, s0.airframe)
    # The target stream is the one the nominal settings draw.
    np.testing.assert_array_equal(reset(keys[0], params)[1].target,
                                  reset(keys[0], make_params("nominal"))[1].target)


def fly_pid(params, factors, n):
    """The PID from the initial condition on the airframe of ``factors``: errors and exits."""
    _, state = ENV.reset(jax.random.PRNGKey(0), params)
    sim = simulator.initialize(airframes.perturb(params.x8, factors), state.sim.body,
                               state.wind_config)
    state = state.replace(sim=sim, airframe=factors)

    def one(carry, key):
        obs, state = carry
        action, _ = PID.act(PIDGains(), (), obs, key)
        obs, state, _, _, _, info = ENV.step_env(key, state, action, params)
        return (obs, state), (state.errors, info["out_of_bounds"])

    keys = jax.random.split(jax.random.PRNGKey(1), n)
    return jax.lax.scan(one, (ENV.observe(state), state), keys)[1]


def test_the_pid_flies_the_extreme_severe_airframes():
    params = fixed_target(make_params("airframes", "severe"), TARGET)
    fly = jax.jit(fly_pid, static_argnums=2)
    low, high = airframes.factor_bounds(airframes.LEVEL_SCALE["severe"])
    errors = {}
    for name, factors in (("low", low), ("high", high), ("nominal", np.ones(airframes.SIZE))):
        err, out = fly(params, jnp.asarray(factors, jnp.float32), 400)
        err = np.abs(np.asarray(err))
        assert not np.asarray(out).any(), name
        assert np.all(err[-100:].max(axis=0) < 0.3 * err[0]), (name, err[-100:].max(axis=0))
        errors[name] = err
    assert np.abs(errors["low"] - errors["nominal"]).max() > 0.01
    assert np.abs(errors["high"] - errors["nominal"]).max() > 0.01


def test_make_params_airframe_settings_and_errors_name_the_bad_value():
    mix = make_params("airframe_mix")
    assert mix.randomize_airframe and mix.airframe_scale == 1.0 and not mix.turbulence
    np.testing.assert_allclose(mix.target_high, np.array([60.0, 30.0]) * DEG, rtol=1e-6)
    gusty = make_params("gusts", "light", airframe_scale=0.5)
    assert gusty.gusts and gusty.randomize_airframe and gusty.airframe_scale == 0.5
    assert not make_params("gusts", "light", airframe_scale=0.0).randomize_airframe
    with pytest.raises(ValueError, match="airframe_mix.*got 'light'"):
        make_params("airframe_mix", "light")
    for scale in (-0.5, 5.0):
        with pytest.raises(ValueError, match=rf"airframe_scale must lie in \[0, 5\).*got {scale}"):
            make_params("nominal", airframe_scale=scale)
    with pytest.raises(ValueError, match="randomize_airframe is False but airframe_scale is 0.5"):
        make_params("nominal", airframe_scale=0.5, randomize_airframe=False)
    with pytest.raises(ValueError, match="randomize_airframe is False but airframe_scale is 0.3"):
        ENV.reset(jax.random.PRNGKey(0), make_params("nominal").replace(airframe_scale=0.3))


@pytest.mark.slow  # float64 recompile; the fast tier's float64 test is test_env's
def test_randomised_airframes_in_float64():
    with jax.enable_x64(True):
        params = make_params("airframes", "severe", variant="gryte")
        obs, state, _ = run(params, reset(jax.random.PRNGKey(0), params)[1], jax.random.PRNGKey(1))
        assert obs.dtype == state.airframe.dtype == jnp.float64
        assert state.sim.body.velocity.dtype == jnp.float64
        assert np.all(np.isfinite(np.asarray(obs)))
        low, high = airframes.factor_bounds(1.5)
        factors = np.asarray(state.airframe)
        assert np.all((factors >= low) & (factors <= high)) and not np.allclose(factors, 1.0)
        x8 = airframes.perturb(params.x8, state.airframe)
        assert x8.cd_table.dtype == x8.cl_alpha.dtype == jnp.float64
