"""An example user controller for ``python -m experiments score``: plain numpy, no JAX.

A hand-tuned PID on the roll and pitch errors, with more roll gain and less pitch damping than
the paper's (Table 1), and a roll-to-pitch feed-forward that adds up-elevator in a bank, where
the lift's vertical share falls. It reads the observation's entries by name
(`x8jax.task.env.OBS_NAMES`):

    python -m experiments score --policy examples/my_controller.py:policy
"""

import numpy as np

from x8jax.task.env import OBS_NAMES

I = {name: OBS_NAMES.index(name) for name in OBS_NAMES}
SATURATION = 0.5236  # rad: the command is u / saturation, as the paper's PID
ROLL_GAINS = (2.0, 0.15, 0.12)  # kp, ki, kd
PITCH_GAINS = (-2.2, -0.35, -0.08)
BANK_FEED_FORWARD = -0.25  # elevator per (1 / cos(phi) - 1)


def policy(obs: np.ndarray) -> np.ndarray:
    """(aileron, elevator) in [-1, 1] for one observation of 14 values."""
    obs = np.asarray(obs, np.float64)
    commands = []
    for (kp, ki, kd), error, integral, rate in (
            (ROLL_GAINS, "err_phi", "int_err_phi", "p"),
            (PITCH_GAINS, "err_theta", "int_err_theta", "q")):
        commands.append(kp * obs[I[error]] + ki * obs[I[integral]] - kd * obs[I[rate]])
    commands[1] += BANK_FEED_FORWARD * (1.0 / max(np.cos(obs[I["phi"]]), 0.3) - 1.0)
    return np.clip(np.asarray(commands), -SATURATION, SATURATION) / SATURATION
