"""The agent contract: an algorithm defined in this file alone, registered, runs through the
sweep CLI, is saved and loaded as a policy, resumes an interrupted training with the same bits
and trains alike from the host loop and as one program; the built-in algorithms are found and
described by the registry."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from experiments.__main__ import main
from x8jax import AttitudeEnv, make_params
from x8jax.agents import checkpoint, registry
from x8jax.agents.config import PresetConfig
from x8jax.agents.host_loop import run_training
from x8jax.agents.trainer import Trainer, train_from
from x8jax.task.policies import Policy, no_state

ENV = AttitudeEnv()


@struct.dataclass
class ConstantHyper:
    step_size: float = 0.5  # how far each iteration moves the action against the mean error


@dataclasses.dataclass(frozen=True)
class ConstantConfig(PresetConfig):
    """Fit one constant action: after each rollout, move it against the mean attitude error."""

    num_iterations: int = 4
    steps_per_iteration: int = 50
    hyper: ConstantHyper = ConstantHyper()

    PRESETS = {"tiny": {}, "quick": {"num_iterations": 8}, "paper": {"num_iterations": 16}}


def constant_act(params, policy_state, obs, key):
    del obs, key
    return jnp.clip(params["action"], -1.0, 1.0), policy_state


CONSTANT_POLICY = Policy(init=no_state, act=constant_act)


def make_constant_trainer(config: ConstantConfig, env_params) -> Trainer:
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
                   policy=CONSTANT_POLICY, num_iterations=config.num_iterations,
                   env_steps_per_iteration=config.steps_per_iteration, env_steps_init=0,
                   default_hyper=config.hyper)


CONSTANT = registry.Algorithm(
    name="constant", config_type=ConstantConfig, make_trainer=make_constant_trainer,
    policy=lambda config: CONSTANT_POLICY,
    variants={"base": registry.BASE, "avp": registry.avp((0.25, 0.25, 0.5))},
    description="a constant action fitted to the errors (a test of the agent contract)")


@pytest.fixture
def constant():
    """The test algorithm, registered for one test only."""
    registry.register(CONSTANT)
    yield CONSTANT
    registry.REGISTRY.pop(CONSTANT.name)


def test_a_new_algorithm_runs_through_the_sweep_cli(constant, tmp_path, capsys):
    out = tmp_path / "sweep"
    args = ["run", "nominal", "--algos", "constant", "--preset", "tiny", "--out", str(out)]
    assert main(args) == 0
    records = json.loads((out / "summary.json").read_text())
    assert {(r["controller"], r["variant"], r["refs"]) for r in records} == {
        ("constant", "base", refs) for refs in ("easy", "medium", "hard")}
    assert all(np.isfinite(r["rmse"]) and r["train_env_steps"] == 4 * 50 for r in records)
    saved = checkpoint.load_policy(records[0]["policy_path"])
    assert saved.policy is CONSTANT_POLICY and saved.config == ConstantConfig.preset("tiny")
    assert saved.params["action"].shape == (1, 2)  # one seed
    assert main(args) == 0  # a rerun skips everything
    assert "all 3 done, skipped" in capsys.readouterr().out
    assert main(["run", "nominal", "--algos", "constant", "--variants", "avp", "--preset",
                 "tiny", "--out", str(out)]) == 0
    avp = [r for r in json.loads((out / "summary.json").read_text()) if r["variant"] == "avp"]
    assert len(avp) == 3 and avp[0]["train_reward_clips"] == [0.25, 0.25, 0.5]


def test_a_new_algorithm_resumes_with_the_same_bits(constant, tmp_path):
    trainer = constant.make_trainer(constant.config("tiny"), make_params("nominal"))
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    reference, _ = run_training(trainer, keys, progress=None, chunk=1)
    path = str(tmp_path / "training.npz")

    def interrupt(line):
        raise KeyboardInterrupt(line)

    with pytest.raises(KeyboardInterrupt):
        run_training(trainer, keys, progress=interrupt, print_every_s=0.0, chunk=1,
                     checkpoint=path)
    resumed, timing = run_training(trainer, keys, progress=None, chunk=2, checkpoint=path)
    assert timing["resumed_from"] == 1
    for a, b in zip(jax.tree.leaves(reference), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.allclose(np.asarray(resumed["policy_params"]["action"]), 0.0)  # it moved


@pytest.mark.slow  # trains a second time in one program
def test_the_host_loop_trains_what_the_single_program_trains(constant):
    """`run_training` (vmapped init, chunked loop) against ``jit(vmap(train_from(trainer)))``,
    the one program a notebook compiles, for two models and for one alone: equal up to the
    float rounding of separate compilations. (Each algorithm's own tests check that a model's
    bits do not depend on what is trained beside it in one program.)"""
    trainer = constant.make_trainer(constant.config("tiny"), make_params("nominal"))
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    single = jax.device_get(jax.jit(jax.vmap(train_from(trainer)))(keys))
    hosted, timing = run_training(trainer, keys, progress=None, chunk=3)
    alone, _ = run_training(trainer, keys[:1], progress=None, chunk=3)
    assert timing["env_steps_per_model"] == 4 * 50
    first_model = jax.tree.map(lambda x: x[:1], single)
    for got, want in ((hosted, single), (alone, first_model)):
        for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    actions = single["policy_params"]["action"]
    assert not np.allclose(actions, 0.0) and not np.allclose(actions[0], actions[1])


def test_registry_describes_the_built_in_algorithms():
    assert registry.names()[:3] == ("ppo", "sac", "tdmpc2")
    ppo = registry.get("ppo")
    assert ppo.config("paper", "caps").hyper.caps_lambda == registry.CAPS_WEIGHT
    assert ppo.config("paper").hyper.caps_lambda == 0.0
    clips = ppo.train_params("avp", make_params("nominal")).reward_clips
    np.testing.assert_allclose(np.asarray(clips), (0.45, 0.45, 0.1))
    assert registry.get("sac").wind_variant == "caps"
    tdmpc2 = registry.get("tdmpc2")
    assert tdmpc2.wind_variant == "avp" and tdmpc2.paper_table_variants == ("base", "avp")
    base = make_params("nominal")
    assert registry.get("sac").train_params("base", base) is base


def test_registry_errors_name_what_exists():
    with pytest.raises(ValueError, match="ppo"):
        registry.get("a2c")
    with pytest.raises(ValueError, match="caps"):
        registry.get("ppo").config("paper", "smooth")
    with pytest.raises(ValueError, match="wind_variant"):
        registry.register(dataclasses.replace(CONSTANT, name="broken", wind_variant="caps"))
