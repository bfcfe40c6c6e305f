"""Side-by-side speed: JSBSim on our X8 (one process, a Python loop, as the paper drove it)
against x8jax's batched environment (vmap over environments, lax.scan over steps, float32).

JSBSim's figure counts env-like steps: write the aileron, elevator and throttle commands, one
``run()``, read the eight observed properties. x8jax's counts `AttitudeEnv.step` (auto-reset
included) with the PID acting, in float32 as training runs. Both are best-of-3 after warm-up.
"""

from __future__ import annotations

import os
import platform
import tempfile
import time

import jax
import numpy as np

from x8jax import PID, AttitudeEnv, PIDGains, make_params
from validation.jsbsim_model import COMMANDS, write_aircraft
from validation.runner import load_x8, make_plan, start_jsbsim

OBSERVED = ("attitude/phi-rad", "attitude/theta-rad", "velocities/vt-fps", "velocities/p-rad_sec",
            "velocities/q-rad_sec", "velocities/r-rad_sec", "aero/alpha-rad", "aero/beta-rad")


def machine() -> str:
    device = jax.devices()[0]
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
            f"jax {jax.__version__} on {device.platform}")


def jsbsim_steps_per_second(p, steps: int, earth: str = "wgs84", repeats: int = 3) -> dict:
    """Env-like JSBSim steps/s and bare ``run()``/s on the generated X8, one process."""
    with tempfile.TemporaryDirectory(prefix="x8jsbsim-") as root:
        fdm = load_x8(write_aircraft(p, root, earth))
        start_jsbsim(fdm, make_plan(1, inputs=np.zeros((1, 3))))
        get, put = fdm.get_property_value, fdm.set_property_value
        commands = np.random.default_rng(0).uniform(-0.05, 0.05, (steps, 2))

        def env_like():
            for k in range(steps):
                put(COMMANDS[0], commands[k, 0])
                put(COMMANDS[1], commands[k, 1])
                put(COMMANDS[2], 0.13)
                fdm.run()
                for name in OBSERVED:
                    get(name)

        def bare():
            for _ in range(steps):
                fdm.run()

        rates = {}
        for name, loop in (("env_like", env_like), ("run_only", bare)):
            best = np.inf
            for _ in range(repeats):
                fdm.reset_to_initial_conditions(0)
                t0 = time.perf_counter()
                loop()
                best = min(best, time.perf_counter() - t0)
            rates[name] = steps / best
    return rates


def x8jax_steps_per_second(batch: int, steps: int, repeats: int = 3) -> float:
    """Batched AttitudeEnv.step with the PID acting, float32: env-steps/s."""
    with jax.enable_x64(False):
        env, params, gains = AttitudeEnv(), make_params("nominal"), PIDGains()

        def run(key):
            _, states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, batch),
                                                                params)
            obs = jax.vmap(env.observe)(states)

            def body(carry, step_key):
                obs, states = carry
                actions = jax.vmap(lambda o: PID.act(gains, (), o, None)[0])(obs)
                obs, states, _, _, _, _ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
                    jax.random.split(step_key, batch), states, actions, params)
                return (obs, states), None

            (obs, _), _ = jax.lax.scan(body, (obs, states), jax.random.split(key, steps))
            return obs.sum()

        run = jax.jit(run)
        run(jax.random.PRNGKey(0)).block_until_ready()
        best = np.inf
        for i in range(repeats):
            t0 = time.perf_counter()
            run(jax.random.PRNGKey(i + 1)).block_until_ready()
            best = min(best, time.perf_counter() - t0)
    return batch * steps / best


def measure(p, quick: bool) -> dict:
    """Both figures, measured one after the other in this process, and their ratio."""
    jsb_steps = 5_000 if quick else 20_000
    batch, steps = (256, 200) if quick else (2048, 500)
    jsb = jsbsim_steps_per_second(p, jsb_steps)
    ours = x8jax_steps_per_second(batch, steps)
    return {"machine": machine(), "jsbsim_env_like_steps_per_s": jsb["env_like"],
            "jsbsim_run_only_steps_per_s": jsb["run_only"], "jsbsim_steps": jsb_steps,
            "x8jax_env_steps_per_s": ours, "x8jax_batch": batch, "x8jax_scan_steps": steps,
            "ratio": ours / jsb["env_like"]}
