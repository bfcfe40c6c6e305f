"""Oracle MPPI (beyond the paper): TD-MPC2's planner on the true simulator instead of a model.

The planner is `x8jax.agents.tdmpc2.planner.plan`, unchanged (its sampling, elites, weights,
warm start and the action drawn from the elites), fed a "model" whose latent is the env state
itself, flattened, with the reward of the transition that produced it appended: ``next`` is
`AttitudeEnv.step_env` on the no-wind settings, ``reward`` and ``value`` read the stored
reward, and there is no policy prior (``num_pi_trajs = 0``). The planner's score
sum_t gamma^t R(z_t) + gamma^H V(z_H) then equals gamma times the H-step discounted task
return sum_t gamma^t r_t of the sequence plus a constant (the reward stored in the start
state), so it ranks sequences exactly by their true return; there is no terminal value.

The true state is tracked in the policy state: a copy of the env state stepped with the
policy's own actions (the actuator chain, throttle loop, heading and position follow exactly),
re-synchronised at every step with what the observation gives: target, errors and their
integrals, and with ``resync`` (default) the flight state (attitude, rates, airspeed, alpha,
beta, via `linear.full_state`, whose integrator histories are refilled as at a run_ic). Without
wind and without ``resync`` the copy is the true state (to round-off: the test finds its body
rates within 1e-5 rad/s); ``resync`` trades that for a state that follows the real one under
wind, where the planner plans with still air from the observed air-relative state.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from flax import struct
from jax.flatten_util import ravel_pytree

from x8jax.agents import registry
from x8jax.agents.tdmpc2.config import TDMPC2Config
from x8jax.agents.tdmpc2.planner import initial_mean, plan
from x8jax.agents.tdmpc2.world_model import ModelFunctions
from x8jax.control import linear
from x8jax.task.env import ACTION_SIZE, AttitudeEnv, EnvParams, EnvState
from x8jax.task.policies import Policy
from x8jax.task.scenarios import make_params

ENV = AttitudeEnv()


@dataclasses.dataclass(frozen=True)
class OracleConfig:
    """MPPI settings; the defaults are the paper's TD-MPC2 planner (Table 4: horizon 3, 512
    samples, 64 elites, 6 iterations). A longer ``horizon`` is ours."""

    horizon: int = 3
    num_samples: int = 512
    num_elites: int = 64
    iterations: int = 6
    temperature: float = 0.5
    min_std: float = 0.05
    max_std: float = 2.0
    discount: float = 0.99
    resync: bool = True

    def planner_config(self) -> TDMPC2Config:
        """The TD-MPC2 config `plan` reads (checked there: sizes, elites <= samples)."""
        return TDMPC2Config().replace(
            horizon=self.horizon, num_samples=self.num_samples, num_elites=self.num_elites,
            iterations=self.iterations, temperature=self.temperature, min_std=self.min_std,
            max_std=self.max_std, discount=self.discount, num_pi_trajs=0)


@struct.dataclass
class OracleParams:
    env_params: EnvParams  # the simulator the planner rolls forward (still air)


@struct.dataclass
class OracleMemory:
    """The policy state: the tracked env state, the planner's mean, whether it has started."""

    shadow: EnvState
    mean: jnp.ndarray  # (H, A)
    started: jnp.ndarray  # bool


def oracle_params(config: OracleConfig, env_params: EnvParams) -> OracleParams:
    """The planner's simulator: ``env_params`` without wind, on the nominal airframe (the
    oracle knows the X8 it was designed for, not an episode's perturbation of it)."""
    del config
    still = make_params("nominal")
    return OracleParams(env_params=env_params.replace(
        wind=still.wind, turbulence=False, gusts=False, airframe_scale=still.airframe_scale,
        randomize_airframe=False))


def simulator_model(env_params: EnvParams, unravel) -> ModelFunctions:
    """The env as a `ModelFunctions` over flat latents [state..., reward of the last step]."""
    def transition(z, action):
        _, state, reward, _, _, _ = ENV.step_env(jax.random.PRNGKey(0), unravel(z[:-1]),
                                                 action, env_params)
        return jnp.concatenate([ravel_pytree(state)[0], reward[None].astype(z.dtype)])

    def no_prior(params, z, key):
        return jnp.zeros(z.shape[:-1] + (ACTION_SIZE,), z.dtype)

    return ModelFunctions(encode=lambda params, obs: obs,
                          next=lambda params, z, a: jax.vmap(transition)(z, a),
                          reward=lambda params, z, a: z[..., -1], prior_action=no_prior,
                          prior_mean_action=lambda params, z: no_prior(params, z, None),
                          value=lambda params, z, a, key: z[..., -1])


def synchronised(config: OracleConfig, env_params: EnvParams, shadow: EnvState, obs) -> EnvState:
    """The tracked state with what ``obs`` shows written into it (see the module doc)."""
    shadow = shadow.replace(target=obs[6:8] + obs[0:2], errors=obs[6:8],
                            error_integral=obs[12:14], last_action=obs[10:12])
    if not config.resync:
        return shadow
    memory = linear.ControllerMemory(shadow.sim.actuators, shadow.airspeed_integral)
    return linear.full_state(env_params, linear.observed_state(obs, memory), shadow)


@functools.lru_cache(maxsize=None)
def oracle_policy(config: OracleConfig) -> Policy:
    """MPPI on the simulator as a `Policy` (params `OracleParams`); cached per config so the
    evaluation's compiled rollout is reused."""
    planner = config.planner_config()

    def init(key):
        return OracleMemory(shadow=ENV.reset(key, EnvParams())[1],
                            mean=initial_mean(planner), started=jnp.asarray(False))

    def act(params: OracleParams, memory: OracleMemory, obs, key):
        env_params = params.env_params
        k_reset, k_plan = jax.random.split(key)
        fresh = ENV.reset(k_reset, env_params)[1]
        shadow = jax.tree.map(lambda s, f: jnp.where(memory.started, s, f), memory.shadow, fresh)
        shadow = synchronised(config, env_params, shadow, obs)
        flat, unravel = ravel_pytree(shadow)
        latent = jnp.concatenate([flat, jnp.zeros((1,), flat.dtype)])
        action, mean = plan(planner, simulator_model(env_params, unravel), None, latent,
                            memory.mean, k_plan, explore=False)
        shadow = ENV.step_env(k_reset, shadow, action, env_params)[1]
        return action, OracleMemory(shadow=shadow, mean=mean, started=jnp.asarray(True))

    return Policy(init=init, act=act)


registry.register(registry.Designed(
    name="mppi-oracle", config_type=OracleConfig, policy=oracle_policy, params=oracle_params,
    description="beyond the paper: TD-MPC2's MPPI on the true simulator (x8jax.control.oracle)"))
