"""An algorithm defined outside the package, in this one file: a toy learner the sweeps run.

It fits one constant action: after each rollout of ``steps_per_iteration`` steps it moves the
action against the mean attitude error (roll right and pitch up when the errors say so, the
PID's signs). It has what every algorithm has (docs/interfaces.md): a config with presets
(`x8jax.agents.config.PresetConfig`, at least ``tiny``), a trainer factory returning the
`x8jax.agents.trainer.Trainer` contract, the `Policy` its parameters fly, and its registration
at the end. Run it through a sweep without installing anything:

    python -m experiments run nominal --algos toy --preset tiny --import examples/toy_agent.py

(or install a package that names this module in its ``x8jax.agents`` entry points).
"""

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from x8jax.agents import registry
from x8jax.agents.config import PresetConfig
from x8jax.agents.trainer import Trainer
from x8jax.task.env import AttitudeEnv
from x8jax.task.policies import Policy, no_state

ENV = AttitudeEnv()


@struct.dataclass
class ToyHyper:
    step_size: float = 0.5  # how far each iteration moves the action against the mean error


@dataclasses.dataclass(frozen=True)
class ToyConfig(PresetConfig):
    """Fit one constant action: after each rollout, move it against the mean attitude error."""

    num_iterations: int = 4
    steps_per_iteration: int = 50
    hyper: ToyHyper = ToyHyper()

    PRESETS = {"tiny": {}, "quick": {"num_iterations": 8}, "paper": {"num_iterations": 16}}


def toy_act(params, policy_state, obs, key):
    del obs, key
    return jnp.clip(params["action"], -1.0, 1.0), policy_state


TOY_POLICY = Policy(init=no_state, act=toy_act)


def make_toy_trainer(config: ToyConfig, env_params) -> Trainer:
    def init(key, hyper):
        k_env, key = jax.random.split(key)
        obs, env_state = ENV.reset(k_env, env_params)
        state = {"action": jnp.zeros(2), "obs": obs, "env_state": env_state, "key": key,
                 "step_size": jnp.asarray(hyper.step_size)}
        return state, {}

    def update(state, index):
        del index

        def one(carry, key):
            obs, env_state = carry
            obs, env_state, reward, _, _, _ = ENV.step(key, env_state, state["action"],
                                                       env_params)
            return (obs, env_state), (reward, obs[6:8])

        key, k_steps = jax.random.split(state["key"])
        (obs, env_state), (rewards, errors) = jax.lax.scan(
            one, (state["obs"], state["env_state"]),
            jax.random.split(k_steps, config.steps_per_iteration))
        # Roll right and pitch up when the errors say so (the PID's signs: aileron +, elevator -).
        push = state["step_size"] * jnp.mean(errors, axis=0) * jnp.array([1.0, -1.0])
        state = {**state, "action": jnp.clip(state["action"] + push, -1.0, 1.0), "obs": obs,
                 "env_state": env_state, "key": key}
        return state, {"episode_return": rewards.sum(), "mean_error": jnp.abs(errors).mean()}

    return Trainer(init=init, update=update, policy_params=lambda s: {"action": s["action"]},
                   policy=TOY_POLICY, num_iterations=config.num_iterations,
                   env_steps_per_iteration=config.steps_per_iteration, env_steps_init=0,
                   default_hyper=config.hyper)


TOY = registry.register(registry.Algorithm(
    name="toy", config_type=ToyConfig, make_trainer=make_toy_trainer,
    policy=lambda config: TOY_POLICY,
    variants={"base": registry.BASE, "avp": registry.avp((0.25, 0.25, 0.5))},
    description="a constant action fitted to the errors (examples/toy_agent.py)",
    in_paper=False))
