"""Shared fixtures: the default X8 and a helper that flies the bare simulator."""

import jax
import jax.numpy as jnp
import pytest

from x8jax import simulator, x8_params
from x8jax.wind import WindConfig

# Start JAX now, on its default devices (one CPU device unless XLA_FLAGS says otherwise): the
# command line called in-process then keeps that count instead of splitting the CPU into one
# device per core (`x8jax.agents.sharding.use_cpu_cores`), so every test file sees the same
# devices whatever ran before it. Subprocess tests start their own JAX.
jax.devices()


def still_air(dtype=jnp.float32) -> WindConfig:
    z3 = jnp.zeros((3,), dtype)
    return WindConfig(steady_ned=z3, gust_ned=jnp.zeros((2, 3), dtype), turbulence_w20=jnp.zeros((), dtype),
                      turbulence_row=jnp.asarray(0), turbulence_heading=jnp.zeros((), dtype))


def fly(p, commands, throttle=0.0, body=None, config=None, dt=0.01, integrator="jsbsim"):
    """Fly the simulator open loop through ``commands`` (steps, 2); returns the state history."""
    body = simulator.initial_body(600.0, 16.97) if body is None else body
    config = still_air() if config is None else config
    state = simulator.initialize(p, body, config)

    def one(s, u):
        s = simulator.step(p, s, u, throttle, config, jnp.zeros(4), -1, dt,
                           simulator.SimSwitches(integrator, turbulence=False, gusts=False))
        return s, s

    return jax.lax.scan(one, state, jnp.asarray(commands))[1]


@pytest.fixture
def x8():
    return x8_params()
