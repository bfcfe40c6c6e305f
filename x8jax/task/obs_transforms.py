"""The observation transforms learners may opt into: `scale_obs` (unit order) and the lateral
mirror (`mirror_obs`, `mirror_action`). The environment itself always observes raw values
(`x8jax.task.env.observation`); these act on its observations from outside."""

from __future__ import annotations

import jax.numpy as jnp

from x8jax.task.env import OBS_NAMES, OBS_SIZE


# Ours, for learners that opt in (TD-MPC2's and SAC's ``obs_scaling``, APG always): the
# airspeed, about 60 km/h, centred on the airspeed loop's 60 km/h reference and scaled by
# 10 km/h; raw, its constant offset dominates a network's first layer. Every other entry is
# centred near 0 in its own unit (rad, rad/s, [-1, 1], rad s) and left as it is; the error
# integrals spread widely only in poor flights (docs/tdmpc2.md has the spreads).
_AIRSPEED = OBS_NAMES.index("airspeed_kmh")
OBS_CENTRE = tuple(60.0 if i == _AIRSPEED else 0.0 for i in range(OBS_SIZE))
OBS_SCALE = tuple(10.0 if i == _AIRSPEED else 1.0 for i in range(OBS_SIZE))


def scale_obs(obs):
    """Observations centred and scaled to unit order (`OBS_CENTRE`, `OBS_SCALE`)."""
    if jnp.shape(obs)[-1:] != (OBS_SIZE,):
        raise ValueError(f"observations end in {OBS_SIZE} values ({', '.join(OBS_NAMES)}); "
                         f"got shape {jnp.shape(obs)}")
    return (obs - jnp.asarray(OBS_CENTRE, obs.dtype)) / jnp.asarray(OBS_SCALE, obs.dtype)


# The lateral mirror (left <-> right), ours, for learners that opt in (SAC's
# ``mirror_augment``): the X8 and the task are symmetric about the body's x-z plane, so flying
# the target (-phi_ref, theta_ref) with the aileron commands negated gives the mirrored
# observations and the same rewards (to the bit without wind, tests/test_env.py). Under wind
# drawn in random directions (the scenarios' default) and on randomised airframes the mirrored
# flight is as likely as the flight; a wind set to blow from one side is not mirrored. Mirroring
# negates the roll-side entries and keeps the rest; it commutes with `scale_obs`, whose centres
# are zero on every negated entry.
MIRRORED_OBS = ("phi", "p", "r", "err_phi", "beta", "last_aileron", "int_err_phi")
OBS_MIRROR = tuple(-1.0 if name in MIRRORED_OBS else 1.0 for name in OBS_NAMES)
ACTION_MIRROR = (-1.0, 1.0)  # aileron negated, elevator kept


def mirror_obs(obs):
    """The observation (..., 14), raw or scaled, of the mirrored flight."""
    return obs * jnp.asarray(OBS_MIRROR, obs.dtype)


def mirror_action(action):
    """The action (..., 2) of the mirrored flight."""
    return action * jnp.asarray(ACTION_MIRROR, action.dtype)
