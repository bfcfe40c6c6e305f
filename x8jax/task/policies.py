"""The policy interface every controller implements, and the PID baseline.

A `Policy` is a pair of pure functions:

* ``init(key) -> policy_state``: the memory a controller carries through an episode (a PID
  needs none, a planner keeps its mean), created at every episode start;
* ``act(policy_params, policy_state, obs, key) -> (action, policy_state)``: a (2,) action in
  [-1, 1] (aileron, elevator) for one 14-value observation.

``policy_params`` is a pytree (gains, network weights); evaluating several trained seeds is a
`vmap` over its leading axis. Learned policies act deterministically when evaluated.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
from flax import struct

PolicyState = Any


class Policy(NamedTuple):
    init: Callable[[Any], PolicyState]
    act: Callable[[Any, PolicyState, jnp.ndarray, Any], tuple]


@struct.dataclass
class PIDGains:
    """The paper's Table 1. Derivative on the measured body rate; output saturated at 30 deg."""

    roll: jnp.ndarray = struct.field(default_factory=lambda: jnp.array([1.5, 0.1, 0.1]))
    pitch: jnp.ndarray = struct.field(default_factory=lambda: jnp.array([-2.0, -0.3, -0.1]))
    saturation: float = 0.5236  # rad; the command is u / saturation


def pid_act(gains: PIDGains, policy_state, obs, key):
    """u = kp e + ki int(e dt) - kd rate, from the observation's errors, integrals and rates."""
    del key
    error = obs[6:8]
    integral = obs[12:14]
    rate = jnp.stack([obs[3], obs[4]])  # p for roll, q for pitch
    k = jnp.stack([gains.roll, gains.pitch])
    u = k[:, 0] * error + k[:, 1] * integral - k[:, 2] * rate
    u = jnp.clip(u, -gains.saturation, gains.saturation)
    return u / gains.saturation, policy_state


def no_state(key):
    del key
    return ()


PID = Policy(init=no_state, act=pid_act)
