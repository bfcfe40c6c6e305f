import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import x8_params
from x8jax.sim.actuators import (init_actuators, lag_coefficients, second_order_coefficients,
                             step_actuators)
from x8jax.sim.params import SURFACE_RATE_LIMIT_200


def run_chain(p, commands, throttle_commands=None):
    throttle_commands = jnp.zeros(len(commands)) if throttle_commands is None else throttle_commands

    def one(s, inputs):
        u, t = inputs
        s = step_actuators(p, s, u, t, 0.01)
        return s, s

    return jax.lax.scan(one, init_actuators(), (jnp.asarray(commands), throttle_commands))[1]


def test_tustin_coefficients_at_100_hz(x8):
    ca, cb, cc, cd, ce = second_order_coefficients(x8.surface_wn, x8.surface_zeta, 0.01)
    np.testing.assert_allclose([ca, cb, cc, cd, ce],
                               [0.1277396, 0.2554792, 0.1277396, -0.7664375, 0.2773958],
                               atol=2e-7)
    assert (ca + cb + cc) / (1 + cd + ce) == pytest.approx(1.0)  # unit DC gain
    np.testing.assert_allclose(lag_coefficients(5.0, 0.01), [0.0243902, 0.951220], atol=1e-6)


def test_surface_step_response_matches_jsbsim(x8):
    states = run_chain(x8, jnp.tile(jnp.array([1.0, -1.0]), (8, 1)))
    documented = [0.0669, 0.2519, 0.4420, 0.5364, 0.5560, 0.5448, 0.5308, 0.5232]
    np.testing.assert_allclose(states.surface_filter[:, 0, 0], documented, atol=1e-4)
    np.testing.assert_allclose(states.surface_filter[:, 0, 1], -np.array(documented), atol=1e-4)
    # The output is clipped, the filter state is not (it overshoots about 6 %).
    assert float(states.surfaces[:, 0].max()) == pytest.approx(x8.surface_limit)
    assert float(states.surface_filter[:, 0, 0].max()) > x8.surface_limit * 1.05


def test_rate_limit_after_the_filter():
    p = x8_params(rate_limit=True)
    states = run_chain(p, jnp.tile(jnp.array([1.0, 0.0]), (30, 1)))
    moves = jnp.diff(jnp.concatenate([jnp.zeros(1), states.surfaces[:, 0]]))
    assert float(moves.max()) == pytest.approx(SURFACE_RATE_LIMIT_200 * 0.01, rel=1e-5)
    assert float(states.surfaces[-1, 0]) == pytest.approx(p.surface_limit, rel=1e-4)
    free = run_chain(x8_params(), jnp.tile(jnp.array([1.0, 0.0]), (30, 1)))
    assert float(jnp.diff(free.surfaces[:, 0]).max()) > 0.1  # unlimited: ~19 rad/s


def test_throttle_lag_converges_to_command(x8):
    states = run_chain(x8, jnp.zeros((300, 2)), jnp.full(300, 0.5))
    assert float(states.throttle[-1]) == pytest.approx(0.5, abs=1e-3)
    t63 = int(jnp.argmax(states.throttle > 0.5 * (1 - np.exp(-1)))) + 1
    assert 18 <= t63 <= 22  # tau = 0.2 s
