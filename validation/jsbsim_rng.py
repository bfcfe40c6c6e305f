"""JSBSim's turbulence random numbers, reproduced exactly.

The PyPI wheel of JSBSim is built against GCC's standard library, and its Milspec turbulence
draws from a private generator seeded by ``atmosphere/randomseed``:

* engine ``std::minstd_rand0``: x <- 16807 x mod (2^31 - 1), seeded with seed mod (2^31 - 1)
  (1 if that is 0);
* a uniform in [0, 1) from two draws (``std::generate_canonical<double, 53>``);
* normals by Marsaglia's polar method, the second value of each pair cached for the next call
  (``std::normal_distribution``).

With the same seed, `JSBSimNormals` yields the very normals JSBSim feeds its turbulence
filters, so the JAX turbulence can be driven by them and compared trace for trace.
"""

from __future__ import annotations

import math

import numpy as np

MODULUS = 2**31 - 1
MULTIPLIER = 16807
CANONICAL_RANGE = float(MODULUS - 1)  # max - min + 1 of minstd_rand0: 2147483646
BELOW_ONE = math.nextafter(1.0, 0.0)
NORMALS_PER_FRAME = 4  # n_u, n_v, n_w, n_p


class JSBSimNormals:
    """The standard normal stream of JSBSim's turbulence generator for one seed."""

    def __init__(self, seed: int):
        seed = int(seed)
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.state = seed % MODULUS or 1
        self.saved = None

    def draw(self) -> int:
        """One step of minstd_rand0, in 1 ... 2^31 - 2."""
        self.state = (MULTIPLIER * self.state) % MODULUS
        return self.state

    def uniform(self) -> float:
        """generate_canonical<double, 53>: two draws, low digit first."""
        low = float(self.draw() - 1)
        high = float(self.draw() - 1)
        u = (low + high * CANONICAL_RANGE) / (CANONICAL_RANGE * CANONICAL_RANGE)
        return BELOW_ONE if u >= 1.0 else u

    def normal(self) -> float:
        """Marsaglia polar method with a cached second value, as libstdc++."""
        if self.saved is not None:
            value, self.saved = self.saved, None
            return value
        while True:
            x = 2.0 * self.uniform() - 1.0
            y = 2.0 * self.uniform() - 1.0
            r2 = x * x + y * y
            if 0.0 < r2 <= 1.0:
                break
        scale = math.sqrt(-2.0 * math.log(r2) / r2)
        self.saved = x * scale
        return y * scale

    def normals(self, count: int) -> np.ndarray:
        return np.array([self.normal() for _ in range(count)])


def turbulence_normals(seed: int, frames: int, skipped_frames: int) -> np.ndarray:
    """(frames, 4) normals for the turbulence frames after ``skipped_frames`` already drawn."""
    stream = JSBSimNormals(seed)
    stream.normals(NORMALS_PER_FRAME * skipped_frames)
    return stream.normals(NORMALS_PER_FRAME * frames).reshape(frames, NORMALS_PER_FRAME)
