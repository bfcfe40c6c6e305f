"""JAX's Threefry-2x32 hash compiled unrolled on the CPU: the same bits, sooner.

On the CPU, JAX lowers every threefry hash (each `split`, `fold_in` and draw) to a while loop
of five 4-round blocks, to keep compile times down. A while loop is an XLA fusion barrier: an
environment step held up to 15 of them, and a batch-1024 step ran 1.2-1.4x slower than with
the 20 rounds written out, which compiled no slower here. `use_unrolled_threefry_on_cpu`,
which importing x8jax calls, registers the written-out hash as the CPU lowering of JAX's
``threefry2x32`` primitive, for every program of the process. The hash is integer arithmetic,
so every random bit stays what it was; set ``X8JAX_ROLLED_THREEFRY=1`` before the import to
keep JAX's own lowering. Other platforms are not touched.

The hash is Threefry-2x32 with 20 rounds (Salmon et al., "Parallel random numbers: as easy as
1, 2, 3", SC 2011), the variant JAX's default PRNG uses.
"""

import os
import warnings

import jax
import jax.numpy as jnp
import numpy as np

try:  # public hooks (jax.extend, jax.interpreters); a JAX without them keeps its lowering
    from jax.extend.random import threefry2x32_p
    from jax.interpreters import mlir
except ImportError:
    threefry2x32_p = mlir = None

ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
KEY_PARITY = np.uint32(0x1BD11BDA)
ROLLED_ENV_VAR = "X8JAX_ROLLED_THREEFRY"


def rotate_left(x, bits: int):
    """``x`` (uint32) rotated left by ``bits``."""
    return (jax.lax.shift_left(x, np.uint32(bits))
            | jax.lax.shift_right_logical(x, np.uint32(32 - bits)))


def threefry2x32_unrolled(key0, key1, count0, count1):
    """Threefry-2x32-20 of the counter words ``(count0, count1)`` under the key
    ``(key0, key1)``: five blocks of four mix rounds, a key injection after each."""
    schedule = (key0, key1, key0 ^ key1 ^ KEY_PARITY)
    x0, x1 = count0 + schedule[0], count1 + schedule[1]
    for block in range(5):
        for bits in ROTATIONS[block % 2]:
            x0 = x0 + x1
            x1 = rotate_left(x1, bits) ^ x0
        x0 = x0 + schedule[(block + 1) % 3]
        x1 = x1 + schedule[(block + 2) % 3] + np.uint32(block + 1)
    return x0, x1


def use_unrolled_threefry_on_cpu() -> bool:
    """Lower JAX's threefry hash on the CPU to `threefry2x32_unrolled`, unless
    ``X8JAX_ROLLED_THREEFRY=1``; returns whether it did. Programs lowered before the call keep
    the loop."""
    if os.environ.get(ROLLED_ENV_VAR, "0") not in ("", "0"):
        return False
    if threefry2x32_p is None:
        warnings.warn(f"jax {jax.__version__} has no jax.extend.random.threefry2x32_p: x8jax "
                      "keeps JAX's rolled threefry lowering (slower on the CPU, same bits)")
        return False
    lowering = mlir.lower_fun(
        lambda k0, k1, c0, c1: threefry2x32_unrolled(*jnp.broadcast_arrays(k0, k1, c0, c1)),
        multiple_results=True)
    mlir.register_lowering(threefry2x32_p, lowering, platform="cpu")
    return True


UNROLLED = use_unrolled_threefry_on_cpu()
