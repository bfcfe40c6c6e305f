"""Gain-scheduled discrete LQR with integral action on the attitude errors (beyond the paper).

Design (at setup time, float64): on a grid of (phi, theta) targets, `trim.trim` the X8 at the
airspeed PI's reference, linearise the env's frame there (`linear.linearize`: 21 states, the
two error integrals among them, so the integral action is part of the plant), and solve the
discrete algebraic Riccati equation (`scipy.linalg.solve_discrete_are`) for the gain K of
``u = u* - K (z - z*)``. Weights by Bryson's rule, ``Q_ii = 1 / x_max,i^2`` and
``R_jj = 1 / u_max,j^2``, with the maxima of `LQRConfig` (the attitude error's is the paper's
5 deg band); states without a maximum (airspeed, alpha, beta, the actuator chain, the throttle
loop) carry no weight.

Flight: the target is read from the observation (error + attitude), the trim state, command
and gain are interpolated bilinearly on the grid (clamped at its edges), and the state is the
observed flight state and error integrals plus the controller's own exact copy of the actuator
chain and airspeed PI (`linear.ControllerMemory`, the policy state).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
from flax import struct

from x8jax.agents import registry
from x8jax.control import linear
from x8jax.control.trim import trim, trimmed_state
from x8jax.task.env import EnvParams
from x8jax.sim.params import DEG
from x8jax.task.policies import Policy


@dataclasses.dataclass(frozen=True)
class LQRConfig:
    """The scheduling grid [deg] and Bryson's maxima (ours: no paper setting exists)."""

    roll_grid_deg: tuple = (-60.0, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0)
    pitch_grid_deg: tuple = (-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0)
    max_attitude_error_deg: float = 5.0  # the paper's +-5 deg band
    max_rate_deg_s: float = 60.0  # p, q, r
    # Picked from 5, 10 and 20 deg s on the nominal targets (docs/differentiable.md).
    max_error_integral_deg_s: float = 20.0
    max_command: float = 1.0  # full aileron / elevator

    def __post_init__(self):
        for name in ("roll_grid_deg", "pitch_grid_deg"):
            grid = np.asarray(getattr(self, name), dtype=float)
            if grid.size < 2 or np.any(np.diff(grid) <= 0):
                raise ValueError(f"LQRConfig.{name} must be at least two increasing angles, "
                                 f"got {getattr(self, name)}")
        for name in ("max_attitude_error_deg", "max_rate_deg_s", "max_error_integral_deg_s",
                     "max_command"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LQRConfig.{name} must be positive, got {getattr(self, name)}")

    def weights(self):
        """Bryson's (Q, R) on the `linear.STATE_NAMES` states and the two commands."""
        q = np.zeros(linear.STATE_SIZE)
        q[0:2] = 1.0 / (self.max_attitude_error_deg * DEG) ** 2
        q[2:5] = 1.0 / (self.max_rate_deg_s * DEG) ** 2
        q[linear.ERROR_INTEGRALS] = 1.0 / (self.max_error_integral_deg_s * DEG) ** 2
        return np.diag(q), np.eye(2) / self.max_command**2


@struct.dataclass
class LQRGains:
    """The schedule: per grid point (roll i, pitch j) the trim state, command and LQR gain."""

    roll_grid: jnp.ndarray  # (n,) rad
    pitch_grid: jnp.ndarray  # (m,) rad
    z_trim: jnp.ndarray  # (n, m, 21)
    u_trim: jnp.ndarray  # (n, m, 2)
    gain: jnp.ndarray  # (n, m, 2, 21)
    env_params: EnvParams  # what the controller's memory replays (dt, PI, actuators)


def dlqr(a, b, q, r):
    """The infinite-horizon discrete LQR gain K (u = -K x) and the Riccati solution P."""
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a), p


def as_float64(tree):
    """Every floating leaf of ``tree`` as a float64 array (call under ``jax.enable_x64``)."""
    return jax.tree.map(lambda x: jnp.asarray(x, jnp.float64)
                        if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, tree)


@jax.jit
def linear_models(env_params: EnvParams, roll, pitch):
    """Trim and linear model at every (roll, pitch) pair of two flat arrays [rad] (call under
    ``jax.enable_x64`` with `as_float64` settings for a float64 design)."""
    def one(phi, theta):
        point = trim(env_params, phi, theta)
        return point, linear.linearize(env_params, trimmed_state(env_params, point))
    return jax.vmap(one)(roll, pitch)


def closed_loop_radius(models: linear.LinearModel, gains: LQRGains) -> np.ndarray:
    """Spectral radius of A - B K at every grid point (< 1: the LQR stabilises its model)."""
    a, b = np.asarray(models.a), np.asarray(models.b)
    k = np.asarray(gains.gain).reshape((a.shape[0],) + gains.gain.shape[2:])
    return np.array([np.abs(np.linalg.eigvals(a[i] - b[i] @ k[i])).max()
                     for i in range(a.shape[0])])


def grid_points(config: LQRConfig):
    """The flat (roll, pitch) arrays [rad] of the grid, roll major."""
    roll = np.asarray(config.roll_grid_deg) * DEG
    pitch = np.asarray(config.pitch_grid_deg) * DEG
    return tuple(g.reshape(-1) for g in np.meshgrid(roll, pitch, indexing="ij"))


def grid_models(config: LQRConfig, env_params: EnvParams):
    """Trim points and float64 linear models over the grid (`grid_points` order)."""
    with jax.enable_x64(True):
        return linear_models(as_float64(env_params), *map(jnp.asarray, grid_points(config)))


def schedule(config: LQRConfig, env_params: EnvParams) -> LQRGains:
    """Trim, linearise and solve the LQR at every grid point, in float64; the gains are
    returned in the default float type."""
    dtype = jnp.zeros(()).dtype
    q, r = config.weights()
    _, models = grid_models(config, env_params)
    a, b = np.asarray(models.a), np.asarray(models.b)
    gains = np.stack([dlqr(a[i], b[i], q, r)[0] for i in range(a.shape[0])])
    z_trim, u_trim = np.asarray(models.z), np.asarray(models.u)
    shape = (len(config.roll_grid_deg), len(config.pitch_grid_deg))
    as_default = lambda x: jnp.asarray(x, dtype)
    return LQRGains(roll_grid=as_default(np.asarray(config.roll_grid_deg) * DEG),
                    pitch_grid=as_default(np.asarray(config.pitch_grid_deg) * DEG),
                    z_trim=as_default(z_trim.reshape(shape + (-1,))),
                    u_trim=as_default(u_trim.reshape(shape + (-1,))),
                    gain=as_default(gains.reshape(shape + gains.shape[1:])),
                    env_params=env_params)


def bilinear(grid_x, grid_y, values, x, y):
    """``values`` (n, m, ...) interpolated at (x, y), clamped to the grid."""
    def cell(grid, v):
        i = jnp.clip(jnp.searchsorted(grid, v) - 1, 0, grid.shape[0] - 2)
        w = jnp.clip((v - grid[i]) / (grid[i + 1] - grid[i]), 0.0, 1.0)
        return i, w
    (i, wx), (j, wy) = cell(grid_x, x), cell(grid_y, y)
    return ((1 - wx) * (1 - wy) * values[i, j] + wx * (1 - wy) * values[i + 1, j]
            + (1 - wx) * wy * values[i, j + 1] + wx * wy * values[i + 1, j + 1])


def lqr_act(gains: LQRGains, memory: linear.ControllerMemory, obs, key):
    """``u = u*(target) - K(target) (z - z*(target))``, clipped; the memory replays it."""
    del key
    target = obs[6:8] + obs[0:2]
    z_trim, u_trim, k = (bilinear(gains.roll_grid, gains.pitch_grid, v, target[0], target[1])
                         for v in (gains.z_trim, gains.u_trim, gains.gain))
    z = linear.observed_state(obs, memory)
    u = jnp.clip(u_trim - k @ (z - z_trim), -1.0, 1.0)
    return u, linear.remember(gains.env_params, memory, obs, u)


LQR = Policy(init=lambda key: linear.initial_memory(), act=lqr_act)


registry.register(registry.Designed(
    name="lqr", config_type=LQRConfig, policy=lambda config: LQR, params=schedule,
    description="beyond the paper: gain-scheduled LQR with integral action (x8jax.control.lqr)"))
