"""`GymnaxAttitudeEnv`: `AttitudeEnv` behind gymnax's `Environment` interface, without gymnax.

PureJaxRL, rejax and Stoix code (and their `LogWrapper`, `VecEnv`, `ClipAction` wrappers) is
written against ``gymnax.environments.environment.Environment``: a five-value
``step(key, state, action, params) -> (obs, state, reward, done, info)`` with auto-reset,
``reset(key, params) -> (obs, state)``, ``default_params`` and ``observation_space(params)`` /
``action_space(params)`` returning `Box` spaces. This module gives that interface by wrapping the
pure functions of `x8jax.task.env.AttitudeEnv` (nothing is reimplemented), so such code runs on the X8
unchanged; gymnax itself is not needed.

    env = GymnaxAttitudeEnv(make_params("turbulence", "moderate"))
    obs, state = env.reset(key)                           # params default to env.default_params
    obs, state, reward, done, info = env.step(key, state, action)

``done`` is ``terminated | truncated`` (the task never terminates: episodes end by truncation);
``info`` keeps both, ``final_obs`` (the finished episode's last observation, for bootstrapping
truncated episodes) and ``discount`` (1: no terminal states).

`observation_bounds` (also used by `x8jax.interop.gymnasium_env`) gives the observation's real bounds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from x8jax.task.env import ACTION_SIZE, OBS_NAMES, OBS_SIZE, AttitudeEnv, EnvParams, EnvState
from x8jax.task.scenarios import make_params


ANGULAR = ("phi", "theta", "err_phi", "err_theta", "alpha", "beta", "int_err_phi",
           "int_err_theta")


def observation_bounds(params: EnvParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), float32 (14,), of the observation (`OBS_NAMES`) under ``params``.

    Finite where the env defines a bound: phi, alpha in [-pi, pi] and theta, beta in
    [-pi/2, pi/2] (3-2-1 Euler angles and air angles); airspeed in [0, max_airspeed_kmh]; body
    rates within +-max_rate; the errors within the target range widened by the attitude's
    range; the last surface commands in [-1, 1]; the error integrals within max_steps * dt
    times the largest error (an episode is truncated after max_steps).
    An episode that leaves its bounds (rate or airspeed too large, NaN) ends with one
    observation outside them: that last observation is the reason it ended.
    """
    lo_t = np.asarray(params.target_low, np.float64)
    hi_t = np.asarray(params.target_high, np.float64)
    rate, speed = float(params.max_rate), float(params.max_airspeed_kmh)
    if lo_t.shape != (2,) or hi_t.shape != (2,):
        raise ValueError(f"params must describe one environment (target_low/high of shape (2,)), "
                         f"got {lo_t.shape}; build the spaces from unbatched params")
    attitude = np.array([np.pi, np.pi / 2])
    # The first observation's errors are relative to a zero target (see AttitudeEnv.reset).
    err_lo = np.minimum(lo_t, 0.0) - attitude
    err_hi = np.maximum(hi_t, 0.0) + attitude
    # The integrals sum at most max_steps errors times dt before the episode is truncated.
    integral = float(params.max_steps) * float(params.dt) * np.maximum(-err_lo, err_hi)
    inf = np.inf
    bounds = {
        "phi": (-np.pi, np.pi), "theta": (-np.pi / 2, np.pi / 2), "airspeed_kmh": (0.0, speed),
        "p": (-rate, rate), "q": (-rate, rate), "r": (-rate, rate),
        "err_phi": (err_lo[0], err_hi[0]), "err_theta": (err_lo[1], err_hi[1]),
        "alpha": (-np.pi, np.pi), "beta": (-np.pi / 2, np.pi / 2),
        "last_aileron": (-1.0, 1.0), "last_elevator": (-1.0, 1.0),
        "int_err_phi": (-integral[0], integral[0]), "int_err_theta": (-integral[1], integral[1]),
    }
    low, high = (np.array([bounds[n][i] for n in OBS_NAMES], np.float32) for i in (0, 1))
    # Angles, errors and integrals are float32 results of atan2/asin, differences and sums:
    # widen those bounds by one ulp so a value rounded onto the bound still lies inside.
    angular = np.isin(OBS_NAMES, ANGULAR)
    low = np.where(angular, np.nextafter(low, np.float32(-inf)), low)
    high = np.where(angular, np.nextafter(high, np.float32(inf)), high)
    return low, high


class Box:
    """A box space as gymnax's ``spaces.Box``: ``low``, ``high``, ``shape``, ``dtype``,
    ``sample(key)`` and ``contains(x)``. Infinite bounds sample a normal (or an exponential
    off the one finite bound), as Gymnasium's Box does, instead of uniform's inf/nan."""

    def __init__(self, low, high, shape, dtype=jnp.float32):
        self.shape = tuple(shape)
        self.dtype = dtype
        self.low = jnp.broadcast_to(jnp.asarray(low, dtype), self.shape)
        self.high = jnp.broadcast_to(jnp.asarray(high, dtype), self.shape)

    def sample(self, key) -> jnp.ndarray:
        k_uniform, k_normal, k_exp = jax.random.split(key, 3)
        lo_ok, hi_ok = jnp.isfinite(self.low), jnp.isfinite(self.high)
        uniform = jax.random.uniform(k_uniform, self.shape, self.dtype,
                                     jnp.where(lo_ok, self.low, 0.0),
                                     jnp.where(hi_ok, self.high, 1.0))
        normal = jax.random.normal(k_normal, self.shape, self.dtype)
        tail = jax.random.exponential(k_exp, self.shape, self.dtype)
        return jnp.select([lo_ok & hi_ok, lo_ok, hi_ok],
                          [uniform, self.low + tail, self.high - tail], normal)

    def contains(self, x) -> jnp.ndarray:
        x = jnp.asarray(x)
        return (x.shape == self.shape) & jnp.all((x >= self.low) & (x <= self.high))

    def __repr__(self) -> str:
        return f"Box(shape={self.shape}, dtype={jnp.dtype(self.dtype).name})"


class GymnaxAttitudeEnv:
    """The attitude task as a gymnax ``Environment`` (see the module docstring).

    ``params`` (default ``make_params("nominal")``) becomes ``default_params``, used wherever a
    method gets ``params=None``; every method is pure and jittable, params included.
    """

    def __init__(self, params: EnvParams | None = None, env: AttitudeEnv | None = None):
        self._params = make_params("nominal") if params is None else params
        if not isinstance(self._params, EnvParams):
            raise TypeError(f"params must be an x8jax EnvParams (make_params(...)), got "
                            f"{type(self._params).__name__}")
        self.env = AttitudeEnv() if env is None else env

    @property
    def default_params(self) -> EnvParams:
        return self._params

    def _params_or_default(self, params):
        return self._params if params is None else params

    def step(self, key, state: EnvState, action, params: EnvParams | None = None):
        """One step with auto-reset: ``(obs, state, reward, done, info)``."""
        obs, state, reward, terminated, truncated, info = self.env.step(
            key, state, action, self._params_or_default(params))
        return obs, state, reward, terminated | truncated, self._info(info, terminated, truncated)

    def reset(self, key, params: EnvParams | None = None):
        """A new episode: ``(obs, state)``."""
        return self.reset_env(key, self._params_or_default(params))

    def step_env(self, key, state: EnvState, action, params: EnvParams):
        """One step without the reset: ``(obs, state, reward, done, info)``."""
        obs, state, reward, terminated, truncated, info = self.env.step_env(
            key, state, action, params)
        return obs, state, reward, terminated | truncated, self._info(info, terminated, truncated)

    def reset_env(self, key, params: EnvParams):
        return self.env.reset(key, params)

    @staticmethod
    def _info(info, terminated, truncated):
        return {**info, "terminated": terminated, "truncated": truncated,
                "discount": jnp.where(terminated, 0.0, 1.0)}

    def get_obs(self, state: EnvState, params: EnvParams | None = None) -> jnp.ndarray:
        return self.env.observe(state)

    def discount(self, state: EnvState, params: EnvParams | None = None) -> jnp.ndarray:
        """1: the task has no terminal states (episodes end by truncation only)."""
        return jnp.ones((), self.env.dtype())

    @property
    def name(self) -> str:
        return "x8jax-Attitude"

    @property
    def num_actions(self) -> int:
        """The action's dimension (aileron, elevator), as gymnax's continuous environments."""
        return ACTION_SIZE

    def action_space(self, params: EnvParams | None = None) -> Box:
        """Aileron and elevator commands in [-1, 1]."""
        return Box(-1.0, 1.0, (ACTION_SIZE,), self.env.dtype())

    def observation_space(self, params: EnvParams | None = None) -> Box:
        """The 14 observed values with `observation_bounds`."""
        low, high = observation_bounds(self._params_or_default(params))
        return Box(low, high, (OBS_SIZE,), self.env.dtype())

    def __repr__(self) -> str:
        return f"GymnaxAttitudeEnv({self.name})"
