"""AttitudeEnv: the paper's attitude-control task on the X8, gymnax-style and pure.

``obs, state = env.reset(key, params)`` and
``obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)``.
`step` resets automatically when an episode ends and keeps the last observation of the finished
episode in ``info["final_obs"]`` so learners can bootstrap truncated episodes; `step_env` is the
same step without the reset (the evaluation uses it). The new episode is
``reset(fold_in(key, 1))``, which is ``reset(split(key)[1])`` under JAX's default threefry.
``AttitudeEnv(auto_reset="rows")`` (the default) computes it only for the environments whose
episode ended, ``"select"`` for every one, differentiably (`x8jax.task.auto_reset`). The opt-in
observation transforms of the learners (scaling, the lateral mirror) are `x8jax.task.obs_transforms`.

Observation (14 values, not normalised): phi, theta [rad]; airspeed [km/h]; p, q, r [rad/s];
phi_ref - phi, theta_ref - theta [rad]; alpha, beta [rad]; last aileron and elevator command;
integrals of the two errors [rad s].

Step order (as the paper's environment): 1 gust trigger on the current step index; 2 the action
and the airspeed PI's throttle; 3 one simulator frame; 4 surface positions; 5 errors and their
integrals; 6 observation; 7 reward; 8 truncation. No termination: episodes end by truncation, at
``max_steps`` or when the state leaves its bounds (NaN, a body rate beyond ``max_rate``, airspeed
beyond ``max_airspeed_kmh``).

Airframe randomisation (ours, `x8jax.sim.airframes`): with ``randomize_airframe`` on, each reset
draws the episode's factors (``EnvState.airframe``) at ``airframe_scale`` from a stream of its
key that no other draw uses, and the episode flies ``airframes.perturb(params.x8, factors)``;
off (the default), the airframe is ``params.x8`` and the factors are ones.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from x8jax.sim import airframes, simulator
from x8jax.task.auto_reset import AUTO_RESETS, reset_where
from x8jax.sim.params import DEG, X8Params
from x8jax.sim.wind import (LEVEL_EXCEEDANCE_ROW, LEVEL_TURBULENCE_W20, GustProfile, WindConfig,
                        gust_trigger, stationary_turbulence, steady_wind_heading)

OBS_SIZE = 14
ACTION_SIZE = 2
KMH = 3.6  # km/h per m/s
TURBULENCE_STARTS = ("stationary", "zero")
OBS_NAMES = ("phi", "theta", "airspeed_kmh", "p", "q", "r", "err_phi", "err_theta", "alpha",
             "beta", "last_aileron", "last_elevator", "int_err_phi", "int_err_theta")


@struct.dataclass
class WindDistribution:
    """How an episode's wind is drawn at reset. Zero directions mean "random" (cube rule); each
    gust of an episode draws its own direction, as the paper's environment does.
    ``gust_direction`` is one (3,) direction for every gust or a (gusts, 3) row per gust.

    ``turbulence_start`` says where the turbulence filters start an episode: ``"stationary"``
    (drawn from their stationary distribution, as in the paper's JSBSim 1.1.13, which kept the
    filters running across resets) or ``"zero"`` (JSBSim >= 1.2, which resets them).
    """

    steady_speed: jnp.ndarray = struct.field(default_factory=lambda: jnp.zeros(2))  # U(lo, hi)
    steady_direction: jnp.ndarray = struct.field(default_factory=lambda: jnp.zeros(3))
    gust_peak: jnp.ndarray = struct.field(default_factory=lambda: jnp.zeros(2))  # U(lo, hi)
    gust_direction: jnp.ndarray = struct.field(default_factory=lambda: jnp.zeros(3))
    gust_steps: jnp.ndarray = struct.field(default_factory=lambda: jnp.array([500, 1500]))
    gust_profile: GustProfile = GustProfile()
    # Probabilities of the turbulence levels off, light, moderate, severe.
    turbulence_levels: jnp.ndarray = struct.field(
        default_factory=lambda: jnp.array([1.0, 0.0, 0.0, 0.0]))
    turbulence_start: str = struct.field(pytree_node=False, default="stationary")


@struct.dataclass
class EnvParams:
    x8: X8Params = struct.field(default_factory=X8Params)
    wind: WindDistribution = struct.field(default_factory=WindDistribution)
    dt: float = 0.01
    max_steps: int = 2000
    # Targets (phi_ref, theta_ref) ~ U(target_low, target_high) per episode [rad].
    target_low: jnp.ndarray = struct.field(
        default_factory=lambda: jnp.array([-60.0, -30.0]) * DEG)
    target_high: jnp.ndarray = struct.field(
        default_factory=lambda: jnp.array([60.0, 30.0]) * DEG)
    # Reward clips (c_phi, c_theta, c_delta); c_delta = 0 is the base reward, > 0 adds AVP.
    reward_clips: jnp.ndarray = struct.field(default_factory=lambda: jnp.array([0.5, 0.5, 0.0]))
    # Airspeed PI loop (km/h) driving the throttle.
    airspeed_ref_kmh: float = 60.0
    airspeed_kp: float = 0.5
    airspeed_ki: float = 0.1
    trim_throttle: float = 0.129514
    # Initial condition.
    initial_altitude: float = 600.0
    initial_airspeed: float = 16.97
    # Bounds.
    max_rate: float = 35.0
    max_airspeed_kmh: float = 400.0
    # Airframe randomisation (`x8jax.sim.airframes`): the multiplier of its RANGES.
    airframe_scale: float = 0.0
    # Static switches (see `simulator.SimSwitches`): the integrator, the turbulence filters'
    # airspeed, and whether turbulence, gusts and airframe randomisation are simulated at all
    # (`make_params` derives the last three from the wind and airframe_scale; `check_switches`
    # refuses a wind or scale they would silently ignore).
    integrator: str = struct.field(pytree_node=False, default="jsbsim")
    turbulence_airspeed: str = struct.field(pytree_node=False, default="true")
    turbulence: bool = struct.field(pytree_node=False, default=False)
    gusts: bool = struct.field(pytree_node=False, default=False)
    randomize_airframe: bool = struct.field(pytree_node=False, default=False)

    @property
    def switches(self) -> simulator.SimSwitches:
        return simulator.SimSwitches(self.integrator, self.turbulence, self.gusts,
                                     self.turbulence_airspeed)


def is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_switches(params: EnvParams) -> None:
    """Raise on unknown static choices (`simulator.SimSwitches` names what is allowed), on a
    (concrete) airframe_scale outside [0, airframes.MAX_SCALE), and if a (concrete) wind
    distribution or airframe_scale draws turbulence, gusts or airframes that the switches leave
    off: an EnvParams whose wind or scale was replaced after `make_params` derived them. Traced
    values cannot be checked; reset and step check at trace time, when settings closed over are
    concrete."""
    params.switches  # noqa: B018 -- building the switches validates them
    check_airframe_scale(params)
    wind = params.wind
    if not (is_concrete(wind.turbulence_levels) and is_concrete(wind.gust_peak)):
        return
    for switch, needed, what in (
            ("turbulence", np.any(np.asarray(wind.turbulence_levels)[..., 1:] > 0),
             "turbulence_levels"),
            ("gusts", np.any(np.asarray(wind.gust_peak) > 0), "gust_peak")):
        if needed and not getattr(params, switch):
            raise ValueError(f"EnvParams.{switch} is False but wind.{what} draws {switch}: "
                             f"the switch went stale (set after a replace of the wind?); build "
                             f"the settings with make_params or pass {switch}=True")


def check_airframe_scale(params: EnvParams) -> None:
    """The airframe half of `check_switches`."""
    if not is_concrete(params.airframe_scale):
        return
    scale = np.asarray(params.airframe_scale)
    if not np.all((scale >= 0) & (scale < airframes.MAX_SCALE)):
        raise ValueError(f"airframe_scale must lie in [0, {airframes.MAX_SCALE:g}) (the factors "
                         f"stay positive), got {scale.tolist()}")
    if np.any(scale > 0) and not params.randomize_airframe:
        raise ValueError(f"EnvParams.randomize_airframe is False but airframe_scale is "
                         f"{scale.tolist()}: the switch went stale (set after a replace of "
                         f"airframe_scale?); build the settings with make_params or pass "
                         f"randomize_airframe=True")


@struct.dataclass
class EnvState:
    sim: simulator.SimState
    wind_config: WindConfig
    target: jnp.ndarray  # (2,) phi_ref, theta_ref [rad]
    time_step: jnp.ndarray  # int, steps taken in this episode
    last_action: jnp.ndarray  # (2,)
    errors: jnp.ndarray  # (2,) reference minus attitude [rad]
    error_integral: jnp.ndarray  # (2,) [rad s]
    airspeed_integral: jnp.ndarray  # airspeed PI integral [km/h s]
    airframe: jnp.ndarray  # (airframes.SIZE,) the episode's airframe factors; ones when off


# fold_in(key, d) is split(key, n)[d] under JAX's default (partitionable) threefry, in one hash
# where split(key) takes two.
# A step's key: its turbulence noise and, where the episode ends, the fresh episode's reset key.
STEP_STREAM, RESET_STREAM = 0, 1
# A reset key's airframe draw: d = 1 would be reset's wind key; no split of the reset key
# reaches this d.
AIRFRAME_STREAM = 0x8A1F


def draw_airframe(key, params: EnvParams, dtype) -> jnp.ndarray:
    """An episode's airframe factors from its reset ``key``: drawn from
    ``fold_in(key, AIRFRAME_STREAM)``, so every other draw is unchanged, when
    ``params.randomize_airframe``; else ones."""
    if not params.randomize_airframe:
        return jnp.ones((airframes.SIZE,), dtype)
    return airframes.draw_factors(jax.random.fold_in(key, AIRFRAME_STREAM),
                                  params.airframe_scale, dtype)


def computed_once(x):
    """``x``, bit for bit (``x + 0``; a -0 becomes +0), written out once.

    XLA's CPU fusion copies an elementwise producer into each of its consumers. The
    turbulence normals' inverse-erf polynomial, copied into every fusion that reads the new
    filter state, made a turbulent step 1.3x slower, and 5x once the hash they come from was
    written out too (`x8jax.sim.threefry`). A reduction is never copied into its consumers, so
    ``x`` summed with zeros over a new axis of two is computed once.
    """
    return jnp.sum(jnp.stack([x, jnp.zeros_like(x)], axis=-1), axis=-1)


def draw_turbulence_normals(key, dtype):
    """The frame's four turbulence normals (n_u, n_v, n_w, n_p) from ``key``."""
    return computed_once(jax.random.normal(key, (4,), dtype))


def flown_airframe(params: EnvParams, factors) -> X8Params:
    """The X8Params an episode flies: ``params.x8`` itself when the switch is off."""
    return airframes.perturb(params.x8, factors) if params.randomize_airframe else params.x8


def observation(attitude, airspeed, rates, errors, alpha, beta, last_action, error_integral):
    """The 14 observed values (`OBS_NAMES`) from the attitude (phi, theta) [rad], airspeed [m/s],
    body rates (3,), errors (2,) and their integrals, alpha, beta and the last action."""
    return jnp.concatenate([attitude, jnp.reshape(airspeed * KMH, (1,)), rates, errors,
                            jnp.stack([alpha, beta]), last_action, error_integral])


def airspeed_throttle(params: EnvParams, airspeed, integral):
    """The airspeed PI on the throttle: ``(throttle, new integral)`` for the airspeed [m/s]
    and the integral so far of the error [km/h s]."""
    speed_error = params.airspeed_ref_kmh - airspeed * KMH
    integral = integral + speed_error * params.dt
    throttle = jnp.clip(params.trim_throttle + params.airspeed_kp * speed_error
                        + params.airspeed_ki * integral, 0.0, 1.0)
    return throttle, integral


def random_direction(key, dtype):
    """A unit vector from a point drawn uniformly in the cube [-1, 1]^3."""
    v = jax.random.uniform(key, (3,), dtype, -1.0, 1.0)
    n = jnp.linalg.norm(v)
    return jnp.where(n > 1e-6, v / jnp.maximum(n, 1e-6), jnp.array([1.0, 0.0, 0.0], dtype))


def chosen_direction(key, direction, dtype):
    """``direction`` normalised, or a random one where it is zero."""
    direction = jnp.asarray(direction, dtype)
    n = jnp.linalg.norm(direction)
    return jnp.where(n > 0, direction / jnp.where(n > 0, n, 1.0), random_direction(key, dtype))


def sample_wind(key, dist: WindDistribution, dtype) -> WindConfig:
    k_speed, k_dir, k_peak, k_gdir, k_level = jax.random.split(key, 5)
    steady_speed = jax.random.uniform(k_speed, (), dtype, dist.steady_speed[0],
                                      dist.steady_speed[1])
    steady = steady_speed * chosen_direction(k_dir, dist.steady_direction, dtype)
    peak = jax.random.uniform(k_peak, (), dtype, dist.gust_peak[0], dist.gust_peak[1])
    gusts = dist.gust_steps.shape[0]
    gust_keys = jax.random.split(k_gdir, gusts)
    directions = jnp.broadcast_to(dist.gust_direction, (gusts, 3))
    gust = peak * jax.vmap(lambda k, d: chosen_direction(k, d, dtype))(gust_keys, directions)
    level = jax.random.choice(k_level, 4, p=dist.turbulence_levels)
    return WindConfig(steady_ned=steady, gust_ned=gust,
                      turbulence_w20=jnp.asarray(LEVEL_TURBULENCE_W20, dtype)[level],
                      turbulence_row=jnp.asarray(LEVEL_EXCEEDANCE_ROW)[level],
                      turbulence_heading=steady_wind_heading(steady))


# |phi|, |theta| where the paper's hard reference class starts (45 and 25 deg): the start of the
# band `AttitudeEnv.draw_target` draws its edge targets from.
EDGE_LOW = (45.0 * DEG, 25.0 * DEG)


class AttitudeEnv:
    """Track a constant (phi, theta) target with aileron and elevator; throttle holds 60 km/h."""

    obs_size = OBS_SIZE
    action_size = ACTION_SIZE

    def __init__(self, auto_reset: str = "rows", edge_targets: float = 0.0):
        """``edge_targets`` (ours; 0, the paper's, by default): the fraction of episodes whose
        target is drawn at the edge of the target range, in the paper's hard class
        (`draw_target`)."""
        if auto_reset not in AUTO_RESETS:
            raise ValueError(f"unknown auto_reset {auto_reset!r}; choose one of {AUTO_RESETS}")
        if not 0.0 <= edge_targets <= 1.0:
            raise ValueError(f"edge_targets must be a fraction in [0, 1], got {edge_targets!r}")
        self.auto_reset = auto_reset
        self.edge_targets = float(edge_targets)

    @property
    def default_params(self) -> EnvParams:
        return EnvParams()

    def dtype(self):
        return jnp.zeros(()).dtype  # float32, or float64 under jax_enable_x64

    def reset(self, key, params: EnvParams, turbulence=None):
        """A new episode; ``turbulence`` (6,) gives the filter state to start from (a replay
        carrying it across episodes), None draws it as ``params.wind.turbulence_start`` says.
        The episode's airframe is drawn here too (`draw_airframe`)."""
        check_switches(params)
        dtype = self.dtype()
        k_target, k_wind = jax.random.split(key)
        k_wind, k_turbulence = jax.random.split(k_wind)
        target = self.draw_target(k_target, params, dtype)
        config = sample_wind(k_wind, params.wind, dtype)
        body = simulator.initial_body(params.initial_altitude, params.initial_airspeed, dtype)
        if turbulence is None:
            turbulence = self.initial_turbulence(k_turbulence, config, params)
        airframe = draw_airframe(key, params, dtype)
        sim = simulator.initialize(flown_airframe(params, airframe), body, config, turbulence)
        zero2 = jnp.zeros((2,), dtype)
        attitude = simulator.attitude(sim)[:2]
        state = EnvState(sim=sim, wind_config=config, target=target,
                         time_step=jnp.asarray(0, jnp.int32), last_action=zero2,
                         errors=-attitude,  # the first observation's errors are relative to 0
                         error_integral=zero2, airspeed_integral=jnp.zeros((), dtype),
                         airframe=airframe)
        return self.observe(state), state

    def draw_target(self, key, params: EnvParams, dtype):
        """The episode's target, U(target_low, target_high). With ``edge_targets`` > 0 that
        fraction of episodes draws each angle's magnitude from `EDGE_LOW` (where the paper's
        hard class starts) to the range's end instead, with a random sign, clipped to the
        range; a fixed target (low == high, as evaluation flies) stays as it is."""
        target = jax.random.uniform(key, (2,), dtype, params.target_low, params.target_high)
        if self.edge_targets == 0.0:
            return target
        k_pick, k_magnitude, k_sign = jax.random.split(jax.random.fold_in(key, 1), 3)
        end = jnp.maximum(jnp.abs(params.target_low), jnp.abs(params.target_high))
        start = jnp.minimum(jnp.asarray(EDGE_LOW, dtype), end)
        magnitude = jax.random.uniform(k_magnitude, (2,), dtype, start, end)
        sign = jnp.where(jax.random.bernoulli(k_sign, 0.5, (2,)), 1.0, -1.0).astype(dtype)
        edge = jnp.all(params.target_high > params.target_low) & (
            jax.random.uniform(k_pick, (), dtype) < self.edge_targets)
        edge_target = jnp.clip(sign * magnitude, params.target_low, params.target_high)
        return jnp.where(edge, edge_target, target)

    def initial_turbulence(self, key, config: WindConfig, params: EnvParams):
        """The turbulence filter state an episode starts in (None: zero). A stationary start
        is drawn at the initial altitude and the held airspeed (``airspeed_ref_kmh``), the
        conditions the filters ran in before the episode began (the span is not randomised:
        ``params.x8.span`` is every airframe's)."""
        start = params.wind.turbulence_start
        if start not in TURBULENCE_STARTS:
            raise ValueError(f"unknown turbulence_start {start!r}; choose one of "
                             f"{TURBULENCE_STARTS}")
        if not params.turbulence or start == "zero":
            return None
        dtype = config.steady_ned.dtype
        return stationary_turbulence(jax.random.normal(key, (6,), dtype), config,
                                     params.initial_altitude, params.airspeed_ref_kmh / KMH,
                                     params.x8.span, params.dt)

    def observe(self, state: EnvState) -> jnp.ndarray:
        sim = state.sim
        return observation(simulator.attitude(sim)[:2], sim.air.airspeed, sim.body.rates,
                           state.errors, sim.air.alpha, sim.air.beta, state.last_action,
                           state.error_integral)

    def reward(self, state: EnvState, action, params: EnvParams):
        c_phi, c_theta, c_delta = (params.reward_clips[i] for i in range(3))
        r_phi = jnp.clip(jnp.abs(state.errors[0]) / 3.3, 0.0, c_phi)
        r_theta = jnp.clip(jnp.abs(state.errors[1]) / 2.25, 0.0, c_theta)
        r_delta = jnp.clip(jnp.mean(jnp.abs(action - state.last_action)) / 2.0, 0.0, c_delta)
        reward = -(r_phi + r_theta + r_delta)
        return jnp.where(jnp.isfinite(reward), reward, -(c_phi + c_theta + c_delta))

    def out_of_bounds(self, state: EnvState, params: EnvParams):
        sim = state.sim
        values = jnp.concatenate([sim.body.position, sim.body.velocity, sim.body.quaternion,
                                  sim.body.rates])
        return (~jnp.all(jnp.isfinite(values)) | jnp.any(jnp.abs(sim.body.rates) > params.max_rate)
                | (sim.air.airspeed * KMH > params.max_airspeed_kmh))

    def step_env(self, key, state: EnvState, action, params: EnvParams, normals=None):
        """One step without auto-reset: (obs, state, reward, terminated, truncated, info).

        ``normals`` (4,): the frame's turbulence normals (n_u, n_v, n_w, n_p), e.g. JSBSim's
        own stream; None draws them from ``key``. An action with a non-finite entry is not
        flown: the surfaces hold the last action, the step is truncated as out of bounds and
        ``info["nonfinite_action"]`` says why, so NaN never reaches the actuator filters.
        The airframe flown is `flown_airframe` of the episode's factors.
        """
        check_switches(params)
        if jnp.shape(action) != (ACTION_SIZE,):
            raise ValueError(f"action must have shape ({ACTION_SIZE},) (aileron, elevator), got "
                             f"{jnp.shape(action)}; vmap step over a batch of environments")
        action = jnp.asarray(action, state.last_action.dtype)
        finite = jnp.all(jnp.isfinite(action))
        action = jnp.where(finite, jnp.clip(action, -1.0, 1.0), state.last_action)
        gust_index = gust_trigger(state.time_step, params.wind.gust_steps)
        throttle, airspeed_integral = airspeed_throttle(params, state.sim.air.airspeed,
                                                        state.airspeed_integral)
        if normals is None:
            normals = (draw_turbulence_normals(key, action.dtype) if params.turbulence
                       else jnp.zeros((4,), action.dtype))
        normals = jnp.asarray(normals, action.dtype)
        sim = simulator.step(flown_airframe(params, state.airframe), state.sim, action, throttle,
                             state.wind_config, normals, gust_index, params.dt, params.switches,
                             params.wind.gust_profile)
        errors = state.target - simulator.attitude(sim)[:2]
        new_state = state.replace(sim=sim, time_step=state.time_step + 1, errors=errors,
                                  error_integral=state.error_integral + errors * params.dt,
                                  airspeed_integral=airspeed_integral)
        reward = self.reward(new_state, action, params)
        new_state = new_state.replace(last_action=action)
        out_of_bounds = self.out_of_bounds(new_state, params) | ~finite
        truncated = (new_state.time_step >= params.max_steps) | out_of_bounds
        info = {"surfaces": sim.actuators.surfaces, "out_of_bounds": out_of_bounds,
                "nonfinite_action": ~finite}
        return self.observe(new_state), new_state, reward, jnp.asarray(False), truncated, info

    def step(self, key, state: EnvState, action, params: EnvParams):
        """One step; a finished episode is replaced by a fresh one (``info["final_obs"]``),
        drawn from ``fold_in(key, RESET_STREAM)`` (`reset_where`); the step's turbulence noise
        from ``fold_in(key, STEP_STREAM)``. Under JAX's default threefry these are
        ``split(key)[1]`` and ``split(key)[0]``, in one threefry hash each instead of two."""
        obs, next_state, reward, terminated, truncated, info = self.step_env(
            jax.random.fold_in(key, STEP_STREAM), state, action, params)
        reset_obs, next_state = self.reset_where(terminated | truncated, key, params, obs,
                                                 next_state)
        info = {**info, "final_obs": obs}
        return reset_obs, next_state, reward, terminated, truncated, info

    def reset_where(self, done, key, params: EnvParams, obs, state: EnvState):
        """``reset(fold_in(key, RESET_STREAM), params)`` where ``done``, else ``(obs, state)``
        (`x8jax.task.auto_reset.reset_where`, in this env's ``auto_reset`` mode)."""
        def fresh_episode(key, params):
            return self.reset(jax.random.fold_in(key, RESET_STREAM), params)

        return reset_where(fresh_episode, self.auto_reset, done, key, params, obs, state)
