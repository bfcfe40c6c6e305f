import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.random import threefry_2x32

from x8jax import AttitudeEnv, make_params

from x8jax.sim import threefry

# Random123's known answers for Threefry-2x32-20: (key, counter) -> output.
KNOWN_ANSWERS = [
    ((0x00000000, 0x00000000), (0x00000000, 0x00000000), (0x6B200159, 0x99BA4EFE)),
    ((0xFFFFFFFF, 0xFFFFFFFF), (0xFFFFFFFF, 0xFFFFFFFF), (0x1CB996FC, 0xBB002BE7)),
    ((0x13198A2E, 0x03707344), (0x243F6A88, 0x85A308D3), (0xC4923A9C, 0x483DF7A0)),
]


@pytest.mark.parametrize("key, count, expected", KNOWN_ANSWERS)
def test_the_unrolled_hash_gives_the_known_answers(key, count, expected):
    key, count = jnp.asarray(key, jnp.uint32), jnp.asarray(count, jnp.uint32)
    direct = threefry.threefry2x32_unrolled(key[0], key[1], count[0], count[1])
    assert [int(x) for x in direct] == list(expected)
    assert [int(x) for x in jax.jit(threefry_2x32)(key, count)] == list(expected)  # as lowered


def test_importing_x8jax_compiles_the_hash_without_a_loop_on_the_cpu():
    assert threefry.UNROLLED
    params = make_params("turbulence", "severe")
    _, state = AttitudeEnv().reset(jax.random.PRNGKey(0), params)
    step = jax.jit(lambda key, state: AttitudeEnv().step_env(key, state, np.zeros(2), params))
    assert "stablehlo.while" not in step.lower(jax.random.PRNGKey(1), state).as_text()


def test_a_jax_without_the_hook_keeps_its_lowering_with_a_warning(monkeypatch):
    monkeypatch.setattr(threefry, "threefry2x32_p", None)
    with pytest.warns(UserWarning, match="rolled threefry lowering"):
        assert not threefry.use_unrolled_threefry_on_cpu()


DRAWS = """
import json, os, sys
import jax, numpy as np
from x8jax import AttitudeEnv, make_params
from x8jax.sim import threefry

def draws():
    key = jax.random.PRNGKey(2024)
    params = make_params("turbulence", "severe")
    env = AttitudeEnv()

    def fly(key):
        obs, state = env.reset(key, params)
        def one(state, k):
            action = jax.random.uniform(jax.random.fold_in(k, 1), (2,), minval=-1, maxval=1)
            obs, state = env.step(k, state, action, params)[:2]
            return state, obs
        return jax.lax.scan(one, state, jax.random.split(key, 50))[1]

    fns = {"bits": lambda: jax.random.bits(key, (1000,)),
           "split": lambda: jax.random.split(key, 7),  # raw uint32 keys (PRNGKey)
           "normal": lambda: jax.random.normal(key, (257,)),
           "flight": lambda: jax.vmap(fly)(jax.random.split(key, 4))}
    out = {name: np.asarray(jax.jit(fn)()).tobytes().hex() for name, fn in fns.items()}
    out["loops"] = jax.jit(fns["normal"]).lower().as_text().count("stablehlo.while")
    return out

rolled = draws()
os.environ.pop(threefry.ROLLED_ENV_VAR)
assert threefry.use_unrolled_threefry_on_cpu()
print(json.dumps({"rolled": rolled, "unrolled": draws(),
                  "x64": bool(jax.config.jax_enable_x64)}))
"""


# Slow tier: two subprocesses compile a turbulent flight under both lowerings (the known answers
# above check the unrolled hash in the fast tier).
@pytest.mark.slow
@pytest.mark.parametrize("x64", ["0", "1"])
def test_the_unrolled_lowering_keeps_every_random_bit(x64):
    """JAX's own (rolled) lowering and ours give the same draws, splits and a turbulent flight's
    observations, bit for bit, in float32 and float64."""
    env = {**os.environ, threefry.ROLLED_ENV_VAR: "1", "JAX_ENABLE_X64": x64}
    out = subprocess.run([sys.executable, "-c", DRAWS], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["x64"] == (x64 == "1")
    rolled, unrolled = result["rolled"], result["unrolled"]
    assert rolled.pop("loops") > 0 and unrolled.pop("loops") == 0  # each lowering in effect
    assert rolled == unrolled
