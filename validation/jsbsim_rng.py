"""JSBSim's turbulence random numbers, reproduced exactly.

The PyPI wheels of JSBSim (1.1.13, which the paper pinned, and 1.3) are built against GCC's
standard library, and their Milspec turbulence draws from the ``FGFDMExec``'s own generator:

* engine ``std::minstd_rand0``: x <- 16807 x mod (2^31 - 1), seeded with seed mod (2^31 - 1)
  (1 if that is 0);
* a uniform in [0, 1) from two draws (``std::generate_canonical<double, 53>``);
* normals by Marsaglia's polar method, the second value of each pair cached for the next call
  (``std::normal_distribution``).

With the same seed, `JSBSimNormals` yields the very normals JSBSim feeds its turbulence
filters, so the JAX turbulence can be driven by them and compared trace for trace.

How a program's calls position the stream (JSBSim 1.1.13, measured on the wheel by
``check_jsbsim_1113.py``; 1.3 seeds through ``atmosphere/randomseed`` instead):

* Seeding. Writing ``simulation/randomseed`` re-seeds at once and clears the cached normal: the
  stream restarts as ``JSBSimNormals(seed)``. 1.1.13 has no ``atmosphere/randomseed`` (writing
  it creates an unused property). A new ``FGFDMExec`` starts as ``JSBSimNormals(0)`` (engine
  state 1); the generators of different ``FGFDMExec`` objects are independent.
* Resets. ``reset_to_initial_conditions`` does not re-seed: the stream continues, unless the
  seed is written before the reset.
* Draws. Active turbulence (Milspec or Tustin, severity > 0, airspeed > 0) takes 4 normals
  (n_u, n_v, n_w, n_p) per frame, and 4 in ``run_ic`` (``NORMALS_PER_RUN_IC``; its frame has
  dt = 0, so they do not move the filters). Nothing is drawn with severity 0. An episode whose
  reset wrote ``simulation/randomseed = seed`` before ``run_ic`` with the turbulence active
  therefore flies ``turbulence_normals(seed, frames, skipped_frames=1)``.
* Sharing. A sensor's Gaussian noise and the ``<random/>`` function take their normals from the
  same stream; the paper's X8 has neither, so its stream is turbulence only.
* Filter state. Separately from the generator, 1.1.13 keeps the Milspec filter history in
  function-level statics: it survives resets and new ``FGFDMExec`` objects in one process
  (JSBSim >= 1.2 resets it with the model).
"""

from __future__ import annotations

import math

import numpy as np

MODULUS = 2**31 - 1
MULTIPLIER = 16807
CANONICAL_RANGE = float(MODULUS - 1)  # max - min + 1 of minstd_rand0: 2147483646
BELOW_ONE = math.nextafter(1.0, 0.0)
NORMALS_PER_FRAME = 4  # n_u, n_v, n_w, n_p
NORMALS_PER_RUN_IC = 4  # 1.1.13: run_ic with the turbulence active draws one frame's worth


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
