"""The torch-free .pt reader (on the paper's files and on crafted ones, malicious included) and the
paper's checkpoints converted into this project's PPO and SAC policies."""

import collections
import os
import pickle
import sys
import types
import zipfile
from pathlib import Path

import jax
import numpy as np
import pytest

import x8jax
from experiments.paper_values import NO_WIND
from x8jax.interop.paper_checkpoints import load_paper_agents
from x8jax.interop.torch_checkpoint import read_torch_file

MODELS = Path(__file__).resolve().parents[2] / "shared" / "paper-models"
needs_models = pytest.mark.skipif(not MODELS.is_dir(), reason=f"no checkpoints at {MODELS}")
PAPER_SEEDS = [1, 2164, 2989, 4508, 6930]


class Storage:
    """A raw float32 storage, pickled by persistent id as torch.save pickles its storages."""

    def __init__(self, key: str, values):
        self.key, self.values = key, np.asarray(values, np.float32)


class Tensor:
    """Pickles as torch does: a call of torch._utils._rebuild_tensor_v2 on a storage."""

    def __init__(self, storage, offset, size, stride):
        self.args = (storage, offset, tuple(size), tuple(stride), False, collections.OrderedDict())

    def __reduce__(self):
        return sys.modules["torch._utils"]._rebuild_tensor_v2, self.args


def tensor(key, array):
    """A contiguous tensor of ``array`` in its own storage."""
    array = np.asarray(array, np.float32)
    stride = tuple(s // 4 for s in array.strides)
    return Tensor(Storage(key, array.ravel()), 0, array.shape, stride)


def write_pt(path, obj, monkeypatch):
    """``obj`` written as torch.save lays a .pt out (zip of data.pkl and data/<key>), pickled
    against stand-in ``torch`` modules so that no torch is needed."""
    torch, utils = types.ModuleType("torch"), types.ModuleType("torch._utils")

    def _rebuild_tensor_v2(*args):
        raise AssertionError("only pickled here")

    _rebuild_tensor_v2.__module__ = "torch._utils"
    _rebuild_tensor_v2.__qualname__ = "_rebuild_tensor_v2"
    utils._rebuild_tensor_v2 = _rebuild_tensor_v2
    torch.FloatStorage = type("FloatStorage", (), {"__module__": "torch"})
    storages = {}

    class Pickler(pickle.Pickler):
        def persistent_id(self, value):
            if not isinstance(value, Storage):
                return None
            storages[value.key] = value.values
            return ("storage", torch.FloatStorage, value.key, "cpu", value.values.size)

    with monkeypatch.context() as m:
        m.setitem(sys.modules, "torch", torch)
        m.setitem(sys.modules, "torch._utils", utils)
        with open(path, "wb") as f, zipfile.ZipFile(f, "w") as archive:
            with archive.open("archive/data.pkl", "w") as data:
                Pickler(data, protocol=2).dump(obj)
            for key, values in storages.items():
                archive.writestr(f"archive/data/{key}", values.tobytes())
            archive.writestr("archive/version", "3\n")
    return path


@needs_models
def test_reader_gives_the_shapes_the_readme_lists():
    ppo = read_torch_file(MODELS / "ppo" / "base" / "seed_1.pt")
    assert ppo["seed"] == 1 and isinstance(ppo["agent"], collections.OrderedDict)
    shapes = {k: v.shape for k, v in ppo["agent"].items()}
    assert shapes["actor_mean.0.weight"] == (64, 14) and shapes["actor_mean.2.weight"] == (64, 64)
    assert shapes["actor_mean.4.weight"] == (2, 64) and shapes["critic.4.weight"] == (1, 64)
    assert shapes["actor_logstd"] == (1, 2)
    assert ppo["agent"]["actor_mean.0.weight"].dtype == np.float32
    actor, q1, q2 = read_torch_file(MODELS / "sac" / "base" / "seed_1.pt")
    assert actor["fc1.weight"].shape == (256, 14) and actor["fc2.weight"].shape == (256, 256)
    assert actor["fc_mean.weight"].shape == actor["fc_logstd.weight"].shape == (2, 256)
    np.testing.assert_array_equal(actor["action_scale"], [[1.0, 1.0]])
    np.testing.assert_array_equal(actor["action_bias"], [[0.0, 0.0]])
    assert q1["fc1.weight"].shape == q2["fc1.weight"].shape == (256, 16)


def test_reader_rebuilds_offsets_and_strides(tmp_path, monkeypatch):
    storage = Storage("0", np.arange(8))
    obj = {"transposed": Tensor(storage, 1, (3, 2), (1, 3)), "scalar": Tensor(storage, 7, (), ()),
           "empty": Tensor(storage, 0, (0, 4), (4, 1))}
    got = read_torch_file(write_pt(tmp_path / "t.pt", obj, monkeypatch))
    np.testing.assert_array_equal(got["transposed"], np.arange(1, 7).reshape(2, 3).T)
    assert got["scalar"].shape == () and got["scalar"] == 7.0
    assert got["empty"].shape == (0, 4)
    with pytest.raises(pickle.UnpicklingError, match="reads past its storage"):
        read_torch_file(write_pt(tmp_path / "bad.pt", Tensor(storage, 4, (3, 2), (2, 1)),
                                 monkeypatch))


class SystemCall:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


class Eval:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return eval, (f"open({str(self.marker)!r}, 'w').close()",)


# Protocol 2 names builtins by their Python 2 module, __builtin__.
@pytest.mark.parametrize("payload, refused", [(SystemCall, f"{os.system.__module__}.system"),
                                              (Eval, "__builtin__.eval")])
def test_a_malicious_pickle_is_refused_and_does_not_run(tmp_path, monkeypatch, payload, refused):
    marker = tmp_path / "ran"
    state = collections.OrderedDict(weight=tensor("0", np.ones((2, 2))), evil=payload(marker))
    path = write_pt(tmp_path / "evil.pt", {"seed": 1, "agent": state}, monkeypatch)
    with pytest.raises(pickle.UnpicklingError, match=f"refused global {refused}"):
        read_torch_file(path)
    assert not marker.exists()


def test_files_that_are_not_torch_zips_are_clear_errors(tmp_path):
    legacy = tmp_path / "legacy.pt"
    legacy.write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(ValueError, match="not a zip"):
        read_torch_file(legacy)


def ppo_state(first_layer_inputs=14):
    rng = np.random.default_rng(0)
    sizes = [(64, first_layer_inputs), (64, 64), (2, 64)]
    state = collections.OrderedDict()
    for i, (out, inp) in zip((0, 2, 4), sizes):
        state[f"actor_mean.{i}.weight"] = tensor(f"w{i}", rng.normal(size=(out, inp)))
        state[f"actor_mean.{i}.bias"] = tensor(f"b{i}", rng.normal(size=out))
    return state


def test_wrong_layouts_and_missing_files_are_clear_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="FW-FlightControl"):
        load_paper_agents(tmp_path, "ppo", "base")
    folder = tmp_path / "ppo" / "base"
    folder.mkdir(parents=True)
    write_pt(folder / "seed_1.pt", {"seed": 1, "agent": ppo_state(13)}, monkeypatch)
    with pytest.raises(ValueError, match=r"seed_1\.pt: layer shapes .*\(13, 64\)"):
        load_paper_agents(tmp_path, "ppo", "base")
    write_pt(folder / "seed_1.pt", {"seed": 2, "agent": ppo_state()}, monkeypatch)
    with pytest.raises(ValueError, match="says seed 1, the checkpoint 2"):
        load_paper_agents(tmp_path, "ppo", "base")
    with pytest.raises(ValueError, match="unknown algorithm 'td3'"):
        load_paper_agents(tmp_path, "td3", "base")
    rng = np.random.default_rng(1)
    actor = collections.OrderedDict(
        action_scale=tensor("s", [[2.0, 2.0]]), action_bias=tensor("a", [[0.0, 0.0]]),
        **{f"{name}.{part}": tensor(f"{name}{part}", rng.normal(size=shape[:1] if part == "bias"
                                                                else shape))
           for name, shape in (("fc1", (8, 14)), ("fc2", (8, 8)), ("fc_mean", (2, 8)),
                               ("fc_logstd", (2, 8))) for part in ("weight", "bias")})
    (tmp_path / "sac" / "base").mkdir(parents=True)
    write_pt(tmp_path / "sac" / "base" / "seed_1.pt", (actor, {}, {}), monkeypatch)
    with pytest.raises(ValueError, match="action_scale is .* sac.POLICY flies tanh"):
        load_paper_agents(tmp_path, "sac", "base")


def numpy_actions(algo, checkpoint, obs):
    """The paper's deterministic actions computed directly from the torch weights."""
    if algo == "ppo":
        sd = checkpoint["agent"]
        layer = lambda x, i: x @ sd[f"actor_mean.{i}.weight"].T + sd[f"actor_mean.{i}.bias"]
        return np.clip(layer(np.tanh(layer(np.tanh(layer(obs, 0)), 2)), 4), -1, 1)
    sd = checkpoint[0]
    layer = lambda x, name: x @ sd[f"{name}.weight"].T + sd[f"{name}.bias"]
    h = np.maximum(layer(np.maximum(layer(obs, "fc1"), 0), "fc2"), 0)
    return np.tanh(layer(h, "fc_mean")) * sd["action_scale"] + sd["action_bias"]


@needs_models
@pytest.mark.parametrize("algo, variant", [("ppo", "caps"), ("sac", "avp")])
def test_converted_policies_act_as_the_papers_networks(algo, variant):
    policy, params, seeds = load_paper_agents(MODELS, algo, variant)
    assert seeds == PAPER_SEEDS
    assert jax.tree.leaves(params)[0].shape[0] == len(PAPER_SEEDS)
    obs = np.random.default_rng(0).normal(size=(16, 14)).astype(np.float32)
    for i, seed in enumerate(seeds):
        ours, _ = policy.act(jax.tree.map(lambda x: x[i], params), (), obs, None)
        theirs = numpy_actions(algo, read_torch_file(MODELS / algo / variant / f"seed_{seed}.pt"),
                               obs)
        np.testing.assert_allclose(np.asarray(ours), theirs, atol=1e-5)


@needs_models
@pytest.mark.slow  # the paper's agents' quality
def test_the_papers_ppo_flies_its_table_5_easy_number():
    policy, params, _ = load_paper_agents(MODELS, "ppo", "base")
    metrics = x8jax.evaluate_policy(policy, params, x8jax.make_params("nominal"), "easy")
    assert metrics["n_seeds"] == 5
    assert metrics["rmse"] == pytest.approx(NO_WIND[("ppo", "base")]["easy"][0], rel=0.02)
