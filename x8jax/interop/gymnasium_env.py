"""Gymnasium 1.x interfaces to `AttitudeEnv`: a single env, a vector env, registered ids.

For Stable-Baselines3, CleanRL, torchrl and other Gymnasium users (``pip install
"x8jax[gymnasium]"``). Both classes wrap the pure JAX functions of `x8jax.task.env.AttitudeEnv`
(jitted; the vector env vmaps them over its sub-environments) and hand out numpy arrays.

    import gymnasium as gym
    import x8jax.interop.gymnasium_env  # registers the ids  # noqa: F401
    env = gym.make("x8jax/Attitude-turbulence-severe-v0")              # AttitudeGymEnv
    envs = gym.make_vec("x8jax/Attitude-nominal-v0", num_envs=16)      # AttitudeVectorEnv

Ids (`ENV_IDS`, `env_id(scenario, level)`): ``x8jax/Attitude-nominal-v0``; ``wind``,
``turbulence`` and ``gusts`` at every level, e.g. ``x8jax/Attitude-gusts-light-v0``; the
training mixes ``x8jax/Attitude-turbulence_mix-v0`` and ``x8jax/Attitude-gusts_mix-v0``.
Keyword arguments of `gym.make` go to `x8jax.make_params` (``max_steps=20``, ``reward="avp"``),
or ``params=`` gives an EnvParams outright.

Seeding: ``reset(seed=s)`` sets the env's key to ``jax.random.PRNGKey(s)``; ``reset()`` without
a seed goes on from the key it holds (the first one draws a seed from ``np_random``). Every
reset and step first splits ``key, sub = jax.random.split(key)``; the single env resets or steps
with ``sub``, the vector env with ``jax.random.split(sub, num_envs)``, one key per
sub-environment. `AttitudeVectorEnv` therefore flies exactly
``jax.vmap(AttitudeEnv().step, in_axes=(0, 0, 0, None))`` fed with those keys.

Episodes: the task has no terminal state (``terminated`` is always False); ``truncated`` is set
at ``max_steps`` or when the aircraft leaves its bounds (``info["out_of_bounds"]``). The single
env does not reset itself (Gymnasium's rule: call ``reset``). The vector env resets finished
sub-environments in the same step, as the JAX `step` does (``metadata["autoreset_mode"] =
AutoresetMode.SAME_STEP``): the returned observation is the new episode's first, and
``info["final_obs"]`` (an object array, None elsewhere) and ``info["final_info"]`` hold the
finished episode's last observation and info where ``info["_final_obs"]`` is True, as
Gymnasium's SyncVectorEnv gives them in that mode.

Observations are float32 (also under ``jax_enable_x64``) with `observation_bounds`.

Rendering (the single env): ``render_mode="rgb_array"`` makes ``render()`` return the current
frame of the episode so far (`x8jax.visual.render`: attitude indicator with the target, roll and pitch
traces with the ±5 deg band, surfaces, wind) as uint8 (368, 720, 3), so
``gymnasium.wrappers.RecordVideo`` records it; ``"human"`` shows each step's frame in a
matplotlib window where a display exists (else a clear error at construction). A rendering env
records each step's `x8jax.visual.flight.FlightRecord` entry on the host by one more small jitted
call (``env.unwrapped.flight_record()`` hands the episode back); without a render mode nothing
is recorded.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from x8jax.visual import render
from x8jax.task.env import ACTION_SIZE, OBS_SIZE, AttitudeEnv, EnvParams
from x8jax.visual.flight import flight_record
from x8jax.interop.gymnax_env import observation_bounds
from x8jax.task.scenarios import MIX_SCENARIOS, SCENARIOS, make_params
from x8jax.sim.wind import LEVELS

NAMESPACE = "x8jax"
WIND_SCENARIOS = tuple(s for s in SCENARIOS if s != "nominal" and s not in MIX_SCENARIOS)
_ENV = AttitudeEnv()


def env_id(scenario: str, level: str = "off") -> str:
    """The registered id of a scenario at a level (``nominal`` and the mixes: level off only)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of {SCENARIOS}")
    if level not in LEVELS:
        raise ValueError(f"unknown wind level {level!r}; choose one of {LEVELS}")
    if scenario in WIND_SCENARIOS:
        return f"{NAMESPACE}/Attitude-{scenario}-{level}-v0"
    if level != "off":
        raise ValueError(f"scenario {scenario!r} has no wind level (it is registered at level "
                         f"'off' only: {env_id(scenario)})")
    return f"{NAMESPACE}/Attitude-{scenario}-v0"


#: Every registered id and its (scenario, level).
ENV_IDS: dict[str, tuple[str, str]] = {
    env_id(s, lvl): (s, lvl) for s in SCENARIOS
    for lvl in (LEVELS if s in WIND_SCENARIOS else ("off",))}


def register_envs() -> None:
    """Register `ENV_IDS` with Gymnasium (single and vector entry points); idempotent."""
    for name, (scenario, level) in ENV_IDS.items():
        if name in gymnasium.registry:
            continue
        gymnasium.register(
            id=name, entry_point=f"{__name__}:AttitudeGymEnv",
            vector_entry_point=f"{__name__}:AttitudeVectorEnv",
            kwargs={"scenario": scenario, "level": level})


def resolve_params(scenario: str, level: str, params: EnvParams | None, overrides) -> EnvParams:
    """``params`` if given (then no overrides), else ``make_params(scenario, level, **overrides)``."""
    if params is None:
        return make_params(scenario, level, **overrides)
    if overrides:
        raise ValueError(f"give either params or make_params keywords, not both "
                         f"(got params and {sorted(overrides)})")
    if not isinstance(params, EnvParams):
        raise TypeError(f"params must be an x8jax EnvParams, got {type(params).__name__}")
    return params


def observation_space(params: EnvParams) -> spaces.Box:
    low, high = observation_bounds(params)
    return spaces.Box(low, high, (OBS_SIZE,), np.float32)


def action_space() -> spaces.Box:
    """Aileron and elevator commands in [-1, 1]."""
    return spaces.Box(-1.0, 1.0, (ACTION_SIZE,), np.float32)


# The pure, jitted functions both classes call: each takes the carried key and returns the next.
# Params are arguments, not constants, so envs that share static settings share the compiled code.
@jax.jit
def single_reset(key, params):
    key, sub = jax.random.split(key)
    return (key, *_ENV.reset(sub, params))


@jax.jit
def single_step(key, state, action, params):
    key, sub = jax.random.split(key)
    return (key, *_ENV.step_env(sub, state, action, params))


@jax.jit
def vector_reset(key, params, template):
    """``template``: any (num_envs,) array; its static shape says how many envs to reset."""
    key, sub = jax.random.split(key)
    keys = jax.random.split(sub, template.shape[0])
    return (key, *jax.vmap(_ENV.reset, in_axes=(0, None))(keys, params))


@jax.jit
def vector_step(key, state, actions, params):
    key, sub = jax.random.split(key)
    keys = jax.random.split(sub, actions.shape[0])
    return (key, *jax.vmap(_ENV.step, in_axes=(0, 0, 0, None))(keys, state, actions, params))


@jax.jit
def reset_record(obs, state):
    """The `x8jax.visual.flight.FlightRecord` entry of a reset (the surfaces at rest, no action)."""
    info = {"surfaces": state.sim.actuators.surfaces, "out_of_bounds": jnp.asarray(False)}
    return flight_record(obs, state, jnp.zeros_like(state.last_action), info, jnp.asarray(True))


step_record = jax.jit(flight_record)


def _seed_key(seed: int | None, np_random: np.random.Generator, key):
    """The key after a reset with ``seed`` (None: keep ``key``, or draw one from ``np_random``)."""
    if seed is not None:
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed must be an int or None, got {seed!r}")
        return jax.random.PRNGKey(seed)
    if key is None:
        return jax.random.PRNGKey(int(np_random.integers(2**31)))
    return key


def _action(action, shape) -> jnp.ndarray:
    action = np.asarray(action, dtype=np.float32)
    if action.shape != shape:
        raise ValueError(f"action must have shape {shape} (aileron, elevator in [-1, 1]), "
                         f"got {action.shape}")
    return jnp.asarray(action)


def _numpy_info(info) -> dict[str, np.ndarray]:
    return {k: np.array(v) for k, v in info.items()}


class AttitudeGymEnv(gymnasium.Env):
    """The attitude task as one ``gymnasium.Env`` (see the module docstring).

    ``scenario``/``level``/``**overrides`` go to `make_params`; ``params`` replaces them.
    """

    metadata = {"render_modes": render.render_modes(), "render_fps": 100}

    def __init__(self, scenario: str = "nominal", level: str = "off",
                 params: EnvParams | None = None, render_mode: str | None = None, **overrides):
        if render_mode == "human" and render.display_problem():
            raise ValueError(render.display_problem())
        if render_mode is not None and render_mode not in ("rgb_array", "human"):
            raise ValueError(f"render_mode {render_mode!r} is not supported; choose one of "
                             f"'rgb_array', 'human' (where a display exists) or None")
        self.params = resolve_params(scenario, level, params, overrides)
        self.observation_space = observation_space(self.params)
        self.action_space = action_space()
        self.render_mode = render_mode
        self._key = None
        self._state = None
        self._history, self._recorded = None, 0  # the episode's FlightRecord buffers
        self._renderer, self._window = None, None

    def _record(self, entry) -> None:
        """Append a step's entry to the episode's host buffers (allocated for max_steps + 1)."""
        entry = jax.device_get(entry)
        if self._recorded == 0:
            size = int(self.params.max_steps) + 1
            self._history = jax.tree.map(lambda x: np.zeros((size,) + np.shape(x),
                                                            np.asarray(x).dtype), entry)
        jax.tree.map(lambda buffer, x: buffer.__setitem__(self._recorded, x), self._history,
                     entry)
        self._recorded += 1
        if self.render_mode == "human":
            self.render()

    def flight_record(self):
        """The episode so far as a `x8jax.visual.flight.FlightRecord` of host arrays, (steps + 1, ...),
        the reset first (rendering envs only): to write a video or stream it to FlightGear."""
        if self.render_mode is None or self._recorded == 0:
            raise gymnasium.error.ResetNeeded("flight_record needs a render_mode and a reset")
        return jax.tree.map(lambda b: b[:self._recorded].copy(), self._history)

    def render(self):
        """The episode's frame so far (``"rgb_array"``), or shown in a window (``"human"``)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: give render_mode="
                                  "'rgb_array' or 'human' to gymnasium.make")
            return None
        if self._recorded == 0:
            raise gymnasium.error.ResetNeeded("call reset before render")
        if self._renderer is None:
            dt = float(self.params.dt)
            self._renderer = render.FlightRenderer(dt * int(self.params.max_steps), dt,
                                                   first_step=0)
        n = self._recorded
        frame = self._renderer.frame(jax.tree.map(lambda b: b[:n], self._history), n - 1)
        if self.render_mode == "human":
            if self._window is None:
                self._window = render.Window(self.metadata["render_fps"])
            self._window.show(frame)
            return None
        return frame

    def close(self):
        if self._window is not None:
            self._window.close()
        super().close()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        self._key = _seed_key(seed, self.np_random, self._key)
        self._key, obs, self._state = single_reset(self._key, self.params)
        if self.render_mode is not None:
            self._recorded = 0
            self._record(reset_record(obs, self._state))
        return np.array(obs, np.float32), {}

    def step(self, action):
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset before step")
        action = _action(action, (ACTION_SIZE,))
        self._key, obs, self._state, reward, terminated, truncated, info = single_step(
            self._key, self._state, action, self.params)
        if self.render_mode is not None and self._recorded <= int(self.params.max_steps):
            self._record(step_record(obs, self._state, action, info, jnp.asarray(True)))
        return (np.array(obs, np.float32), float(reward), bool(terminated), bool(truncated),
                _numpy_info(info))


class AttitudeVectorEnv(VectorEnv):
    """``num_envs`` attitude tasks as one Gymnasium 1.x ``VectorEnv``, stepped by one vmapped,
    jitted JAX call; same-step autoreset (see the module docstring)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, scenario: str = "nominal", level: str = "off",
                 params: EnvParams | None = None, render_mode: str | None = None, **overrides):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported by the vector env; "
                             f"render one env: gymnasium.make(id, render_mode='rgb_array')")
        self.params = resolve_params(scenario, level, params, overrides)
        self.num_envs = int(num_envs)
        self.single_observation_space = observation_space(self.params)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._key = None
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset every sub-environment; ``seed`` is one int (each env's key is split from it).

        ``options={"targets": (num_envs, 2) array}`` [rad] gives each sub-environment's first
        episode its target instead of a drawn one (the paper's protocol flies fixed targets);
        the first observation does not depend on the target, and later episodes draw theirs."""
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed must be one int (the sub-environments' keys are split from "
                            f"it) or None, got {seed!r}")
        super().reset(seed=seed)
        options = dict(options or {})
        targets = options.pop("targets", None)
        if options:
            raise ValueError(f"reset takes only the option 'targets', got {sorted(options)}")
        self._key = _seed_key(seed, self.np_random, self._key)
        self._key, obs, self._state = vector_reset(self._key, self.params,
                                                   jnp.zeros(self.num_envs))
        if targets is not None:
            targets = np.asarray(targets)
            if targets.shape != (self.num_envs, 2):
                raise ValueError(f"options['targets'] must have shape ({self.num_envs}, 2) "
                                 f"(phi_ref, theta_ref per sub-environment), got "
                                 f"{targets.shape}")
            self._state = self._state.replace(
                target=jnp.asarray(targets, self._state.target.dtype))
        return np.array(obs, np.float32), {}

    def step(self, actions):
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset before step")
        self._key, obs, self._state, reward, terminated, truncated, info = vector_step(
            self._key, self._state, _action(actions, (self.num_envs, ACTION_SIZE)), self.params)
        terminated, truncated = np.array(terminated), np.array(truncated)
        return (np.array(obs, np.float32), np.array(reward, np.float64), terminated, truncated,
                self._infos(info, terminated | truncated))

    def _infos(self, info, done: np.ndarray) -> dict[str, Any]:
        """Gymnasium's vector info layout: every key with its ``_key`` mask; where an episode
        ended, ``final_obs`` (object array) and ``final_info`` (its step's info, masked)."""
        info = _numpy_info(info)
        final_obs = info.pop("final_obs").astype(np.float32)
        everyone = np.ones(self.num_envs, np.bool_)
        infos: dict[str, Any] = {}
        for k, v in info.items():
            infos[k], infos[f"_{k}"] = v, everyone.copy()
        if done.any():
            ended = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                ended[i] = final_obs[i]
            final_info: dict[str, Any] = {}
            for k, v in info.items():
                final_info[k], final_info[f"_{k}"] = v.copy(), done.copy()
            infos.update(final_obs=ended, _final_obs=done.copy(), final_info=final_info,
                         _final_info=done.copy())
        return infos


register_envs()
