"""Controllers the experiments know, and how each is obtained (PID: given; agents: trained).

A `Controller` turns (variant, preset, training EnvParams, seeds) into a policy and a batch of
policy parameters with a leading seed axis, ready for `x8jax.evaluate`. Training code registers
its controller here.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from x8jax import PID, PIDGains


@dataclasses.dataclass(frozen=True)
class Controller:
    name: str
    variants: tuple
    trained: bool
    # build(variant, preset, train_params, seeds, progress) -> (policy, params_batch, extras)
    build: Callable


def build_pid(variant, preset, train_params, seeds, progress):
    """The paper's PID: nothing to train, one "seed"."""
    del variant, preset, train_params, seeds, progress
    return PID, jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains()), {}


CONTROLLERS = {
    "pid": Controller("pid", ("base",), trained=False, build=build_pid),
}


def get_controller(name: str) -> Controller:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown algorithm {name!r}; choose from {sorted(CONTROLLERS)}")
    return CONTROLLERS[name]
