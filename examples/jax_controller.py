"""An example pure-JAX controller for ``python -m experiments score``: a proportional-derivative
law on the roll and pitch errors, traced once and flown by x8jax's jitted, vmapped evaluation.

    python -m experiments score --policy examples.jax_controller:policy
"""

import jax.numpy as jnp

GAINS = jnp.array([[2.0, 0.1], [-2.0, -0.1]])  # (roll, pitch) x (kp on the error, kd on the rate)


def policy(obs):
    """(aileron, elevator) in [-1, 1] for one observation of 14 values."""
    error, rate = obs[6:8], jnp.stack([obs[3], obs[4]])
    return jnp.clip(GAINS[:, 0] * error - GAINS[:, 1] * rate, -1.0, 1.0)
