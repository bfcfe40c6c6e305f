"""Interrupted work is not lost: training resumes from its last chunk with the same bits, run
fingerprints follow the configuration, and broken records and progress files name themselves.
(A whole sweep killed with SIGKILL and run again: tests/test_experiments_cli.py.)"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.controllers import make_setup
from x8jax import make_params
from x8jax.agents import ppo, registry, tdmpc2
from x8jax.agents.host_loop import run_training
from x8jax.agents.resume import load_progress, save_progress

KEYS = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])


class Interrupted(Exception):
    pass


def stop_after(calls: int):
    """A progress callback that interrupts training on its ``calls``-th line."""
    seen = []

    def progress(line):
        seen.append(line)
        if len(seen) == calls:
            raise Interrupted(line)
    return progress


@pytest.mark.slow  # PPO trained twice; the fast tier resumes the toy algorithm and TD-MPC2
def test_training_resumes_from_its_last_chunk_with_the_same_bits(tmp_path):
    """PPO in blocks of one model (`sharding.BlockPlacement`); over the default mesh:
    tests/test_registry.py (examples/toy_agent.py, cheap to compile) and TD-MPC2's
    mid-burst resume in tests/test_tdmpc2.py."""
    trainer = ppo.make_trainer(ppo.PPOConfig.preset("tiny"), make_params("nominal", max_steps=300))
    reference, _ = run_training(trainer, KEYS, progress=None, chunk=2, block_size=1)
    path = str(tmp_path / "training.npz")
    with pytest.raises(Interrupted):
        run_training(trainer, KEYS, progress=stop_after(2), print_every_s=0.0, chunk=2,
                     checkpoint=path, block_size=1)
    with np.load(path) as saved:  # two chunks of two iterations were saved
        assert json.loads(saved["position"].tobytes()) == {"next_iteration": 4}
    resumed, timing = run_training(trainer, KEYS, progress=None, chunk=3, checkpoint=path,
                                   block_size=1)
    assert timing["resumed_from"] == 4
    for a, b in zip(jax.tree.leaves(reference), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_saved_tdmpc2_planner_plans_as_before(tmp_path):
    """The world model (layers in tuples) survives the policy format with its tree structure;
    the planner loaded from it gives the same actions and mean."""
    from x8jax.agents import checkpoint
    from x8jax.task.env import ACTION_SIZE, OBS_SIZE
    config = tdmpc2.TDMPC2Config.preset("tiny")
    params = jax.jit(jax.vmap(lambda k: tdmpc2.init_params(config, k, OBS_SIZE, ACTION_SIZE)))(
        jax.random.split(jax.random.PRNGKey(0), 2))
    checkpoint.save_policy(str(tmp_path), "tdmpc2", config, params)
    saved = checkpoint.load_policy(str(tmp_path))
    assert saved.config == config
    assert jax.tree.structure(saved.params) == jax.tree.structure(params)
    obs, key = jnp.linspace(-1.0, 1.0, OBS_SIZE), jax.random.PRNGKey(3)
    act = jax.jit(lambda p: saved.policy.act(jax.tree.map(lambda x: x[1], p),
                                             saved.policy.init(key), obs, key))
    for a, b in zip(jax.tree.leaves(act(params)), jax.tree.leaves(act(saved.params)),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_progress_of_another_run_is_refused_naming_the_leaf(tmp_path):
    path = str(tmp_path / "p.npz")
    save_progress(path, {"a": jnp.zeros(3), "b": jnp.ones((2, 2))}, {"next_iteration": 1})
    with np.load(path) as saved:  # the layout is stored beside the leaves
        assert json.loads(saved["layout"].tobytes()) == [["['a']", [3], "float32"],
                                                         ["['b']", [2, 2], "float32"]]
    with pytest.raises(ValueError, match=r"leaf \['b'\] .*float32\[2, 2\].*needs float32\[2\]"):
        load_progress(path, {"a": jnp.zeros(3), "b": jnp.ones(2)})
    with pytest.raises(ValueError, match=r"leaf \['a'\] .*needs int32\[3\]"):
        load_progress(path, {"a": jnp.zeros(3, jnp.int32), "b": jnp.ones((2, 2))})
    with pytest.raises(ValueError, match=r"leaf \['c'\] is saved as \['b'\]"):  # same shapes
        load_progress(path, {"a": jnp.zeros(3), "c": jnp.ones((2, 2))})
    with pytest.raises(ValueError, match="holds 2 arrays, this run needs 1"):
        load_progress(path, {"a": jnp.zeros(3)})
    assert load_progress(str(tmp_path / "none.npz"), {"a": jnp.zeros(3)}) is None
    tree, position = load_progress(path, {"a": jnp.zeros(3), "b": jnp.zeros((2, 2))})
    np.testing.assert_array_equal(tree["b"], np.ones((2, 2)))
    assert position == {"next_iteration": 1}


def test_truncated_progress_and_records_name_the_file_and_the_way_out(tmp_path):
    from experiments.runner import load_records, run_sweep
    path = tmp_path / "p.npz"
    save_progress(str(path), {"a": jnp.arange(1000.0)}, {"next_iteration": 1})
    path.write_bytes(path.read_bytes()[:-200])
    with pytest.raises(ValueError, match=f"{path}: unreadable .*delete it"):
        load_progress(str(path), {"a": jnp.zeros(1000)})
    summary = tmp_path / "summary.json"
    summary.write_text('[{"controller": "pid", "variant": "ba')
    with pytest.raises(ValueError, match=f"{summary} is not valid JSON .*delete it"):
        load_records(str(summary))
    with pytest.raises(ValueError, match="summary.json is not valid JSON"):
        run_sweep("nominal", str(tmp_path), algos=["pid"])  # refused before any work
    summary.write_text('{"controller": "pid"}')
    with pytest.raises(ValueError, match="a JSON dict, not a list"):
        load_records(str(summary))


def test_records_and_progress_are_fsynced_before_the_rename(tmp_path, monkeypatch):
    from experiments import runner
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: events.append("fsync") or real_fsync(fd))
    monkeypatch.setattr(os, "replace", lambda a, b: events.append("replace") or real_replace(a, b))
    runner.write_json_atomic(str(tmp_path / "summary.json"), [{"rmse": 0.1}])
    save_progress(str(tmp_path / "p.npz"), {"a": jnp.zeros(2)}, {"next_iteration": 0})
    assert events == ["fsync", "replace", "fsync", "replace"]
    assert runner.load_records(str(tmp_path / "summary.json")) == [{"rmse": 0.1}]


def test_fingerprint_follows_config_seeds_and_training_scenario():
    ppo_controller = registry.get("ppo")
    nominal = make_params("nominal")

    def fingerprint(variant="base", preset="tiny", params=nominal, seeds=2):
        return make_setup(ppo_controller, variant, preset, params, seeds).fingerprint()

    assert fingerprint() == fingerprint()
    others = [fingerprint(variant="caps"), fingerprint(variant="avp"), fingerprint(preset="quick"),
              fingerprint(seeds=3), fingerprint(params=make_params("turbulence_mix")),
              fingerprint(params=nominal.replace(max_steps=1000))]
    assert len({fingerprint(), *others}) == 1 + len(others)


def test_a_corrupt_saved_policy_names_its_file_and_the_way_out(tmp_path):
    """A truncated policy.json or params.msgpack (a run killed while writing, a bad copy) is a
    ValueError naming the file and what to do, not a bare decoder error."""
    from x8jax.agents import checkpoint, ppo
    config = ppo.PPOConfig.preset("tiny")
    params = jax.jit(jax.vmap(lambda k: ppo.init_params(k, config)))(
        jax.random.split(jax.random.PRNGKey(0), 1))
    for broken in ("policy.json", "params.msgpack"):
        folder = tmp_path / broken
        checkpoint.save_policy(str(folder), "ppo", config, params)
        checkpoint.load_policy(str(folder))  # whole, it loads
        data = (folder / broken).read_bytes()
        (folder / broken).write_bytes(data[: len(data) // 2])
        with pytest.raises(ValueError, match=f"{broken}.*delete"):
            checkpoint.load_policy(str(folder))
