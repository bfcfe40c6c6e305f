"""Fly one flight plan in both simulators: x8jax (lax.scan over `simulator.step`) and JSBSim.

A `Plan` holds everything both sides need: open-loop inputs or a target, the constant wind, the
gust vector and trigger steps, the turbulence level and its normal deviates. Both sides run the
same controller code (`control_step`: the environment's observation, a policy through the
`Policy` interface -- the paper's PID by default, any deterministic policy will do -- and the
environment's airspeed PI on the throttle) on their own state, from the paper's initial
condition, at 100 Hz, and record the same quantities after every frame.

JSBSim is driven as its pitfalls demand: dt set before the model is loaded; the initial
condition without wind; after ``run_ic`` the wind is zeroed and then written (never the IC wind);
the wind heading fixed before the first frame; the turbulence seed written before ``run_ic`` and
the turbulence switched on after it, so that no normals are spent inside ``run_ic``.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from x8jax.sim import simulator
from x8jax.sim.dynamics import euler_angles
from x8jax.task.env import EnvParams, airspeed_throttle, observation
from x8jax.sim.params import FT, X8Params
from x8jax.task.policies import PID, PIDGains, Policy
from x8jax.sim.wind import GustProfile, WindConfig, gust_trigger, steady_wind_heading
from validation.jsbsim_model import (AIRCRAFT, COMMANDS, SURFACE_POSITIONS, THROTTLE_POSITION,
                                     check_earth, write_aircraft)

os.environ.setdefault("JSBSIM_DEBUG", "0")  # no start-up banner from FGFDMExec
import jsbsim  # noqa: E402

STATES = ("phi", "theta", "psi", "Va", "alpha", "beta", "p", "q", "r", "h")
RECORDED = STATES + ("aileron", "elevator", "throttle", "wind_n", "wind_e", "wind_d")
ENV = EnvParams()  # the task's constants: dt, initial condition, airspeed PI
DT = ENV.dt
INITIAL_ALTITUDE = ENV.initial_altitude
INITIAL_AIRSPEED = ENV.initial_airspeed
# JSBSim 1.3's wind models: every model on, the turbulence filters scaled with the airspeed
# relative to the steady wind and gust (JSBSim 1.1.13, which the paper ran, used the true one).
JSBSIM_13 = simulator.SimSwitches(turbulence=True, gusts=True, turbulence_airspeed="relative")
MILSPEC = 3  # JSBSim's atmosphere/turb-type for the MIL-F-8785C Dryden model


@struct.dataclass
class Plan:
    """One 100 Hz flight: what commands the X8 and what wind it meets (SI units, radians)."""

    inputs: jnp.ndarray  # (steps, 3) aileron, elevator in [-1, 1], throttle in [0, 1]
    closed_loop: jnp.ndarray  # bool: the policy and the airspeed PI instead of ``inputs``
    target: jnp.ndarray  # (2,) phi_ref, theta_ref
    steady_ned: jnp.ndarray  # (3,) constant wind
    gust_ned: jnp.ndarray  # (3,) 1-cos gust peak vector, the same for every gust of the plan
    gust_steps: jnp.ndarray  # (2,) step indices whose frame starts a gust
    turbulence_w20: jnp.ndarray  # m/s
    turbulence_row: jnp.ndarray  # int, 0 = no turbulence
    normals: jnp.ndarray  # (steps, 4) turbulence normals (JAX side)
    turbulence_start: jnp.ndarray  # (6,) filter state x8jax starts from (JSBSim 1.3: zero)
    seed: jnp.ndarray  # int, JSBSim's atmosphere/randomseed (the JSBSim side only)

    @property
    def steps(self) -> int:
        return int(self.inputs.shape[0])

    def wind_config(self) -> WindConfig:
        gust_ned = jnp.broadcast_to(self.gust_ned, (self.gust_steps.shape[0], 3))
        return WindConfig(steady_ned=self.steady_ned, gust_ned=gust_ned,
                          turbulence_w20=self.turbulence_w20,
                          turbulence_row=self.turbulence_row,
                          turbulence_heading=steady_wind_heading(self.steady_ned))


def make_plan(steps: int, *, inputs=None, target=None, steady_ned=(0.0, 0.0, 0.0),
              gust_ned=(0.0, 0.0, 0.0), gust_steps=(-1, -1), turbulence_w20=0.0,
              turbulence_row=0, normals=None, turbulence_start=None, seed=0) -> Plan:
    """A plan in the current default float type; exactly one of ``inputs``, ``target``."""
    if (inputs is None) == (target is None):
        raise ValueError("a plan needs either open-loop inputs or a target, not both")
    dtype = jnp.zeros(()).dtype
    closed_loop = target is not None
    inputs = np.zeros((steps, 3)) if inputs is None else np.asarray(inputs, float)
    if inputs.shape != (steps, 3):
        raise ValueError(f"inputs must be (steps, 3) = ({steps}, 3), got {inputs.shape}")
    normals = np.zeros((steps, 4)) if normals is None else np.asarray(normals, float)
    if normals.shape != (steps, 4):
        raise ValueError(f"normals must be (steps, 4) = ({steps}, 4), got {normals.shape}")
    f = lambda x: jnp.asarray(x, dtype)
    return Plan(inputs=f(inputs), closed_loop=jnp.asarray(closed_loop),
                target=f((0.0, 0.0) if target is None else target), steady_ned=f(steady_ned),
                gust_ned=f(gust_ned), gust_steps=jnp.asarray(gust_steps, jnp.int32),
                turbulence_w20=f(turbulence_w20), turbulence_row=jnp.asarray(turbulence_row),
                normals=f(normals),
                turbulence_start=f(np.zeros(6) if turbulence_start is None else turbulence_start),
                seed=jnp.asarray(int(seed)))


# --- the controller both simulators run -------------------------------------------------------

@struct.dataclass
class ControllerState:
    error_integral: jnp.ndarray  # (2,) [rad s]
    last_action: jnp.ndarray  # (2,)
    airspeed_integral: jnp.ndarray  # [km/h s]
    policy_state: Any  # the policy's own memory (a PID has none)


POLICY_KEY = 0  # closed-loop policies act deterministically; their key is fixed


def controller_init(policy: Policy, dtype) -> ControllerState:
    return ControllerState(error_integral=jnp.zeros((2,), dtype),
                           last_action=jnp.zeros((2,), dtype),
                           airspeed_integral=jnp.zeros((), dtype),
                           policy_state=policy.init(jax.random.PRNGKey(POLICY_KEY)))


def control_step(policy: Policy, policy_params, c: ControllerState, m: jnp.ndarray, first,
                 command, closed_loop, target, env: EnvParams = ENV):
    """Commands for a frame from the measurement ``m`` (the STATES after the frame before).

    The environment's step, unrolled: errors and their integral from the attitude just flown
    (relative to 0 on the ``first`` observation), the 14-value observation, the policy's action
    and the airspeed PI on the throttle; or, open loop, ``command`` (aileron, elevator,
    throttle). Returns (surface commands (2,), throttle, new state).
    """
    phi, theta, _, va, alpha, beta, p, q, r, _ = (m[i] for i in range(len(STATES)))
    errors = jnp.where(first, 0.0, target) - jnp.stack([phi, theta])
    error_integral = c.error_integral + jnp.where(first, 0.0, errors * env.dt)
    obs = observation(jnp.stack([phi, theta]), va, jnp.stack([p, q, r]), errors, alpha, beta,
                      c.last_action, error_integral)
    policy_action, policy_state = policy.act(policy_params, c.policy_state, obs,
                                             jax.random.PRNGKey(POLICY_KEY))
    action = jnp.where(closed_loop, jnp.clip(policy_action, -1.0, 1.0), command[:2])
    pi_throttle, airspeed_integral = airspeed_throttle(env, va, c.airspeed_integral)
    throttle = jnp.where(closed_loop, pi_throttle, command[2])
    return action, throttle, ControllerState(error_integral=error_integral, last_action=action,
                                             airspeed_integral=airspeed_integral,
                                             policy_state=policy_state)


# --- x8jax --------------------------------------------------------------------------------------

def jax_record(sim: simulator.SimState) -> jnp.ndarray:
    """The RECORDED quantities of one frame."""
    phi, theta, psi = euler_angles(sim.body.quaternion)
    return jnp.concatenate([
        jnp.stack([phi, theta, psi, sim.air.airspeed, sim.air.alpha, sim.air.beta]),
        sim.body.rates, -sim.body.position[2:3], sim.actuators.surfaces,
        sim.actuators.throttle[None], sim.wind.total_ned])


def fly_jax_arrays(p: X8Params, plan: Plan, policy: Policy = PID,
                   policy_params=None) -> jnp.ndarray:
    """(steps + 1, len(RECORDED)) records of the flight, the initial frame first.

    ``policy`` flies closed-loop plans (default: the PID with the paper's gains)."""
    policy_params = PIDGains() if policy_params is None else policy_params
    dtype = plan.inputs.dtype
    config = plan.wind_config()
    body = simulator.initial_body(INITIAL_ALTITUDE, INITIAL_AIRSPEED, dtype)
    sim = simulator.initialize(p, body, config, plan.turbulence_start)
    profile = GustProfile()

    def frame(carry, k):
        sim, c = carry
        m = jax_record(sim)[: len(STATES)]
        action, throttle, c = control_step(policy, policy_params, c, m, k == 0,
                                            plan.inputs[k], plan.closed_loop, plan.target)
        sim = simulator.step(p, sim, action, throttle, config, plan.normals[k],
                             gust_trigger(k, plan.gust_steps), DT, JSBSIM_13, profile)
        return (sim, c), jax_record(sim)

    _, records = jax.lax.scan(frame, (sim, controller_init(policy, dtype)),
                              jnp.arange(plan.steps))
    return jnp.concatenate([jax_record(sim)[None], records])


fly_jax_jit = jax.jit(fly_jax_arrays, static_argnames="policy")


def as_trace(records) -> dict:
    records = np.asarray(records, dtype=np.float64)
    trace = {name: records[:, i] for i, name in enumerate(RECORDED)}
    trace["t"] = np.arange(records.shape[0]) * DT
    return trace


def fly_jax(p: X8Params, plan: Plan, policy: Policy = PID, policy_params=None) -> dict:
    """x8jax's flight as a dict of (steps + 1,) arrays keyed by RECORDED and ``t``."""
    policy_params = PIDGains() if policy_params is None else policy_params
    return as_trace(fly_jax_jit(p, plan, policy=policy, policy_params=policy_params))


# --- JSBSim -------------------------------------------------------------------------------------

JSBSIM_READ = (
    ("attitude/phi-rad", 1.0), ("attitude/theta-rad", 1.0), ("attitude/psi-rad", 1.0),
    ("velocities/vt-fps", FT), ("aero/alpha-rad", 1.0), ("aero/beta-rad", 1.0),
    ("velocities/p-rad_sec", 1.0), ("velocities/q-rad_sec", 1.0), ("velocities/r-rad_sec", 1.0),
    ("position/h-sl-ft", FT), (SURFACE_POSITIONS[0], 1.0), (SURFACE_POSITIONS[1], 1.0),
    (THROTTLE_POSITION, 1.0), ("atmosphere/total-wind-north-fps", FT),
    ("atmosphere/total-wind-east-fps", FT), ("atmosphere/total-wind-down-fps", FT),
)
JSBSIM_INTEGRATORS = {  # JSBSim's defaults, which x8jax's "jsbsim" integrator reproduces
    "simulation/integrator/rate/rotational": 1,  # Euler
    "simulation/integrator/rate/translational": 3,  # Adams-Bashforth 2
    "simulation/integrator/position/rotational": 1,  # Euler
    "simulation/integrator/position/translational": 4,  # Adams-Bashforth 3
}
WIND_AXES = ("north", "east", "down")


def load_x8(root: str | Path) -> jsbsim.FGFDMExec:
    """A JSBSim instance of the X8 in ``root`` at 100 Hz (dt set before the model is loaded)."""
    fdm = jsbsim.FGFDMExec(str(root))
    fdm.set_debug_level(0)
    fdm.set_output_path(str(root))
    fdm.set_dt(DT)
    if not fdm.load_model(AIRCRAFT):
        raise RuntimeError(f"JSBSim could not load the generated aircraft in {root}")
    return fdm


def start_jsbsim(fdm: jsbsim.FGFDMExec, plan: Plan) -> None:
    """The paper's initial condition, run_ic, then the plan's wind."""
    for name, value in (("ic/h-sl-ft", INITIAL_ALTITUDE / FT), ("ic/u-fps", INITIAL_AIRSPEED / FT),
                        ("ic/v-fps", 0.0), ("ic/w-fps", 0.0), ("ic/phi-rad", 0.0),
                        ("ic/theta-rad", 0.0), ("ic/psi-true-rad", 0.0), ("ic/p-rad_sec", 0.0),
                        ("ic/q-rad_sec", 0.0), ("ic/r-rad_sec", 0.0), ("ic/lat-geod-deg", 0.0),
                        ("ic/long-gc-deg", 0.0), ("atmosphere/randomseed", int(plan.seed))):
        fdm[name] = value
    for name, value in JSBSIM_INTEGRATORS.items():
        fdm[name] = value
    if not fdm.run_ic():
        raise RuntimeError("JSBSim's run_ic failed")
    for axis in WIND_AXES:
        fdm[f"atmosphere/wind-{axis}-fps"] = 0.0
    fdm["atmosphere/psiw-rad"] = 0.0
    steady = np.asarray(plan.steady_ned, float) / FT
    heading = float(steady_wind_heading(jnp.asarray(plan.steady_ned)))
    if np.any(steady != 0.0):
        # Writing the heading rewrites the wind as horizontal; the components come after it.
        for axis, w in zip(WIND_AXES, steady):
            fdm[f"atmosphere/wind-{axis}-fps"] = w
        fdm["atmosphere/psiw-rad"] = heading % (2.0 * math.pi)
        for axis, w in zip(WIND_AXES, steady):
            fdm[f"atmosphere/wind-{axis}-fps"] = w
    gust = np.asarray(plan.gust_ned, float)
    if np.any(gust != 0.0):
        profile = GustProfile()
        magnitude = float(np.linalg.norm(gust))
        for name, value in (("startup-duration-sec", profile.startup),
                            ("steady-duration-sec", profile.steady),
                            ("end-duration-sec", profile.end),
                            ("magnitude-ft_sec", magnitude / FT), ("frame", 3),
                            ("X-velocity-ft_sec", gust[0] / magnitude),
                            ("Y-velocity-ft_sec", gust[1] / magnitude),
                            ("Z-velocity-ft_sec", gust[2] / magnitude)):
            fdm[f"atmosphere/cosine-gust/{name}"] = value
    if int(plan.turbulence_row) > 0:
        fdm["atmosphere/turb-type"] = MILSPEC
        fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = (
            float(plan.turbulence_w20) / FT)
        fdm["atmosphere/turbulence/milspec/severity"] = int(plan.turbulence_row)


def jsbsim_record(fdm) -> np.ndarray:
    get = fdm.get_property_value
    return np.array([get(name) * scale for name, scale in JSBSIM_READ])


control_step_jit = jax.jit(control_step, static_argnums=0)


def fly_jsbsim(p: X8Params, plan: Plan, earth: str = "flat", root: str | Path | None = None,
               policy: Policy = PID, policy_params=None) -> dict:
    """JSBSim's flight of ``plan`` with the X8 generated from ``p`` over ``earth``.

    ``root`` keeps the generated aircraft (default: a temporary directory, removed after);
    ``policy`` flies closed-loop plans, called once per frame through the Policy interface.
    """
    check_earth(earth)
    if root is None:
        with tempfile.TemporaryDirectory(prefix="x8jsbsim-") as tmp:
            return fly_jsbsim(p, plan, earth, tmp, policy, policy_params)
    policy_params = PIDGains() if policy_params is None else policy_params
    fdm = load_x8(write_aircraft(p, root, earth))
    start_jsbsim(fdm, plan)
    gust_steps = set(int(s) for s in np.asarray(plan.gust_steps))
    gusty = bool(np.any(np.asarray(plan.gust_ned) != 0.0))
    c = controller_init(policy, plan.inputs.dtype)
    inputs = np.asarray(plan.inputs)
    records = [jsbsim_record(fdm)]
    set_value = fdm.set_property_value
    for k in range(plan.steps):
        m = records[-1][: len(STATES)]
        action, throttle, c = control_step_jit(policy, policy_params, c, m, k == 0, inputs[k],
                                               plan.closed_loop, plan.target)
        action = np.asarray(action, float)
        set_value(COMMANDS[0], float(action[0]))
        set_value(COMMANDS[1], float(action[1]))
        set_value(COMMANDS[2], float(throttle))
        if gusty and k in gust_steps:
            set_value("atmosphere/cosine-gust/start", 1)
        if not fdm.run():
            raise RuntimeError(f"JSBSim stopped at frame {k}")
        records.append(jsbsim_record(fdm))
    trace = as_trace(np.stack(records))
    trace["psi"] = np.angle(np.exp(1j * trace["psi"]))  # JSBSim's [0, 2 pi) to (-pi, pi]
    return trace
