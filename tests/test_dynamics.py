import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import fly
from x8jax import x8_params
from x8jax.sim import simulator
from x8jax.sim.dynamics import (euler_angles, ned_to_body, quaternion_from_euler,
                            rotational_acceleration)
from x8jax.sim.params import FT, LBF

LBF_FT = LBF * FT  # N m per lbf ft


@pytest.mark.parametrize("variant, r_dot_sign", [("icinco", -1.0), ("gryte", 1.0)])
def test_pure_roll_moment_signs(variant, r_dot_sign):
    p = x8_params(variant)
    rates_dot = rotational_acceleration(p.ixx, p.iyy, p.izz, p.j13, jnp.zeros(3),
                                        jnp.array([LBF_FT, 0.0, 0.0]))
    assert rates_dot[0] == pytest.approx(5.70, abs=0.01)  # documented for J13 = +0.9343
    assert rates_dot[1] == 0.0
    assert np.sign(rates_dot[2]) == r_dot_sign
    assert abs(rates_dot[2]) == pytest.approx(6.04, abs=0.01)


def test_positive_aileron_rolls_right_positive_elevator_pitches_down(x8):
    steps = 50
    roll = fly(x8, jnp.tile(jnp.array([0.3, 0.0]), (steps, 1)))
    pitch = fly(x8, jnp.tile(jnp.array([0.0, 0.3]), (steps, 1)))
    level = fly(x8, jnp.zeros((steps, 2)))
    assert roll.body.rates[-1, 0] > 0.2
    assert pitch.body.rates[-1, 1] < level.body.rates[-1, 1] - 0.2


def test_gravity_only_free_fall():
    p = x8_params(wing_area=0.0, thrust_per_throttle=0.0)
    states = fly(p, jnp.zeros((100, 2)), throttle=0.0)
    t = 0.01 * np.arange(1, 101)
    v_down = np.asarray(states.body.velocity[:, 2])
    np.testing.assert_allclose(v_down, p.gravity * t, rtol=1e-5)  # AB2 exact for constant accel
    drop = np.asarray(states.body.position[:, 2] + 600.0)
    np.testing.assert_allclose(drop, 0.5 * p.gravity * t**2, atol=p.gravity * 0.01 * 0.01 * 2)
    np.testing.assert_allclose(states.body.velocity[:, 0], 16.97, rtol=1e-6)  # no drag
    np.testing.assert_array_equal(states.body.rates, 0.0)


def test_quaternion_norm_held_under_manoeuvres(x8):
    t = jnp.arange(2000) * 0.01
    commands = jnp.stack([0.8 * jnp.sin(2.0 * t), 0.5 * jnp.sin(3.1 * t)], axis=1)
    states = fly(x8, commands, throttle=0.3)
    norms = jnp.linalg.norm(states.body.quaternion, axis=1)
    assert jnp.max(jnp.abs(norms - 1.0)) < 1e-5
    assert bool(jnp.all(jnp.isfinite(states.body.velocity)))


def test_euler_quaternion_round_trip():
    angles = jnp.array([0.4, -0.3, 2.0])
    q = quaternion_from_euler(*angles)
    np.testing.assert_allclose(euler_angles(q), angles, atol=1e-6)
    t = ned_to_body(q)
    np.testing.assert_allclose(t @ t.T, jnp.eye(3), atol=1e-6)


def test_untrimmed_initial_condition_pitches_up_and_slows(x8):
    """Documented behaviour of the paper's X8 with zero commands: theta ~4.9 deg at 1 s, Va 14.7 m/s at 2 s."""
    states = fly(x8, jnp.zeros((200, 2)))
    theta = jax.vmap(lambda s: simulator.attitude(s))(states)[:, 1]
    assert np.rad2deg(float(theta[99])) == pytest.approx(4.9, abs=0.15)
    assert float(states.air.airspeed[199]) == pytest.approx(14.7, abs=0.05)


def test_rk4_agrees_with_jsbsim_scheme_to_integration_error(x8):
    commands = jnp.tile(jnp.array([0.2, -0.1]), (300, 1))
    a = fly(x8, commands, throttle=0.2)
    b = fly(x8, commands, throttle=0.2, integrator="rk4")
    diff = jnp.abs(jax.vmap(simulator.attitude)(a) - jax.vmap(simulator.attitude)(b))
    # Same physics; JSBSim's rectangular Euler attitude lags RK4 by about dt/2 of rotation.
    assert float(diff.max()) < 1e-2
    assert float(diff.max()) > 1e-7  # ... different integrators


def test_gradient_through_a_step_is_finite(x8):
    config = __import__("conftest").still_air()
    state = simulator.initialize(x8, simulator.initial_body(600.0, 16.97), config)
    state = jax.tree.map(lambda x: x, state)

    def pitch_rate_after(elevator):
        s = state
        for _ in range(3):
            s = simulator.step(x8, s, jnp.stack([0.0, elevator]), 0.2, config, jnp.zeros(4),
                               -1, 0.01, simulator.SimSwitches(turbulence=False, gusts=False))
        return s.derivatives.rates_dot[1]

    g = jax.jit(jax.grad(pitch_rate_after))(0.1)
    assert jnp.isfinite(g) and g < 0.0  # more elevator, more nose-down acceleration


def test_unknown_variant_and_integrator_are_clear_errors(x8):
    with pytest.raises(ValueError, match="icinco"):
        x8_params("skywalker")
    with pytest.raises(ValueError, match="rk4"):
        fly(x8, jnp.zeros((2, 2)), integrator="euler")


@pytest.mark.parametrize("x64", [False, True])
def test_interp_clamped_is_jnp_interp_bit_for_bit(x64):
    """The loop-free table lookup (`aero.interp_clamped`) inside the table, on every break point
    and past both ends, in float32 and float64, on the C_L and C_D tables and the turbulence
    exceedance rows."""
    from x8jax.sim.aero import interp_clamped
    from x8jax.sim.wind import EXCEEDANCE_ALTITUDES_FT, EXCEEDANCE_SIGMA_FT

    with jax.enable_x64(x64):
        dtype = jnp.float64 if x64 else jnp.float32
        p = x8_params()
        tables = [(p.cl_table[0], p.cl_table[1]), (p.cd_table[0], p.cd_table[1])]
        tables += [(EXCEEDANCE_ALTITUDES_FT, row) for row in EXCEEDANCE_SIGMA_FT]
        for xs, ys in tables:
            xs, ys = jnp.asarray(xs, dtype), jnp.asarray(ys, dtype)
            span = xs[-1] - xs[0]
            x = jnp.concatenate([xs, xs[0] - span * jnp.asarray([1.0, 1e-3], dtype),
                                 xs[-1] + span * jnp.asarray([1e-3, 1.0], dtype),
                                 jax.random.uniform(jax.random.PRNGKey(0), (500,), dtype,
                                                    xs[0], xs[-1])])
            ours = jax.jit(interp_clamped)(x, xs, ys)
            assert ours.dtype == dtype
            np.testing.assert_array_equal(np.asarray(ours), np.asarray(jnp.interp(x, xs, ys)))
