"""Shared fixtures (the default X8, a helper that flies the bare simulator) and the two tiers.

**Fast tier** (``python -m pytest``, at most 5 minutes on a 2-core CPU with the compilation
cache below warm; the first run, which fills it, takes longer): every module's
behaviour on tiny shapes: physics, wind, the task, evaluation, each agent's losses and one
short training, the command line's errors, the interfaces, resume and the registry.

**Slow tier** (``python -m pytest -m slow``, CI runs it after the fast one; with it CI's two
tiers take at most 60 minutes): tests marked ``slow``. They are what costs minutes rather than
seconds: trained quality at a real budget (`tests/test_quality.py`), the JSBSim validation, the
notebook, the paper's agents, multi-device and multi-process runs, and the identity checks that
train or compile a whole program a second time (the same bits beside other seeds, after a
resume, through the host loop) where a fast test already runs that program once.

Compilation dominates both tiers, so one persistent compilation cache serves the tests: the
workers and the subprocesses they start share it, so a program compiled twice (the same
evaluation in several files, a subprocess sweep and its rerun) compiles once, and it is kept
between runs, so the next run compiles only what changed. It lives in `cache_folder()`
(``X8JAX_TEST_COMPILATION_CACHE`` names another; ``X8JAX_TEST_COMPILATION_CACHE=fresh`` gives a
run a new empty one, removed at its end), one per JAX version, trimmed to `CACHE_MAX_BYTES` by
JAX itself, least recently used first. A cached program is the program XLA compiles (JAX keys
each entry on the program, its compile options, the devices and the versions), so a warm run
tests what a cold one does, sooner.
"""

import os
import shutil
import tempfile

import jax
import jax.numpy as jnp
import pytest

from x8jax import x8_params

from x8jax.sim import simulator
from x8jax.sim.wind import WindConfig

CACHE_VARIABLE = "X8JAX_TEST_COMPILATION_CACHE"
CACHE_MAX_BYTES = 2 * 1024**3  # a whole run of both tiers writes well under 100 MB


def cache_folder() -> str:
    """The compilation cache kept between runs: under ``$XDG_CACHE_HOME`` (default
    ``~/.cache``), one folder per JAX and jaxlib version."""
    import jaxlib
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(root, "x8jax", f"jax-tests-{jax.__version__}-{jaxlib.__version__}")


def pytest_configure(config):
    """The compilation cache: chosen by the first process (the controller when tests run in
    workers), inherited by the workers and subprocesses through the environment."""
    requested = os.environ.get(CACHE_VARIABLE)
    if requested == "fresh":
        os.environ[CACHE_VARIABLE] = tempfile.mkdtemp(prefix="x8jax-jax-cache-")
        config.add_cleanup(lambda: shutil.rmtree(os.environ.pop(CACHE_VARIABLE), True))
    elif requested is None:
        os.environ[CACHE_VARIABLE] = cache_folder()
    cache = os.environ[CACHE_VARIABLE]
    os.makedirs(cache, exist_ok=True)
    os.environ.update(JAX_COMPILATION_CACHE_DIR=cache, JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
                      JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
                      JAX_COMPILATION_CACHE_MAX_SIZE=str(CACHE_MAX_BYTES))
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_compilation_cache_max_size", CACHE_MAX_BYTES)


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
