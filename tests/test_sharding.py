"""Models split over devices and processes (`x8jax.agents.sharding`).

Forced host devices (``--xla_force_host_platform_device_count``) must be set before JAX starts,
so the trainings run in subprocesses, one per algorithm, which save their results for the
test to compare.

In blocks (`BlockPlacement`, ``--block-size``) every block of models runs the same compiled
program on whatever device it lands, so 4 seeds on 1, 2 and 4 devices, and on two
`jax.distributed` processes, give the same bits (PPO, SAC and TD-MPC2 `tiny`). Each compiles
once per device: the whole file took 1,212 s unloaded on a 2-core CPU (docs/scaling.md), so
these are ``slow`` too, and the default run checks the placements' helpers.

Over a mesh (`MeshPlacement`, the default: one SPMD program) a seed's result does not depend
on padding or on which device trained it as long as each device holds the same number of
models. Across other numbers of models per device XLA compiles other programs (and one for a
single device, unpartitioned), and on this CPU it picks reductions by shape, so they agree only
to float rounding (docs/scaling.md). Those subprocess tests compile every algorithm several more
times, so they are marked ``slow`` and run with ``pytest -m slow``.
"""

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax.agents import sharding

ROOT = Path(__file__).resolve().parents[1]

TRAIN = textwrap.dedent("""
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import jax, jax.numpy as jnp, numpy as np
    from x8jax import make_params
    from x8jax.agents import registry
    from x8jax.agents.host_loop import run_training

    def named_leaves(tree):
        return {jax.tree_util.keystr(path): np.asarray(x)
                for path, x in jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]}

    algorithm, out = registry.get(sys.argv[1]), sys.argv[2]
    trainer = algorithm.make_trainer(algorithm.config("tiny"), make_params("nominal"))
    keys = jnp.stack([jax.random.PRNGKey(s) for s in registry.model_seeds(4)])
    for run in sys.argv[3:]:  # NxD (a mesh) or NxDbB (blocks of B)
        sizes, _, block = run.partition("b")
        n, devices = map(int, sizes.split("x"))
        result, _ = run_training(trainer, keys[:n], progress=None, devices=devices,
                                 block_size=int(block) if block else None)
        np.savez(f"{out}/{run}.npz", **named_leaves(result))
""")

TWO_PROCESSES = textwrap.dedent("""
    import os, sys
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax, numpy as np
    process, port, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    jax.distributed.initialize(f"127.0.0.1:{port}", num_processes=2, process_id=process)
    from experiments.controllers import make_setup, train_agent
    from x8jax import make_params
    from x8jax.agents import registry, sharding

    if process == 1:  # reach the gather later than gloo's 30 s set-up would wait
        import time; time.sleep(float(sys.argv[4]))
    sharding.set_default_block_size(1)
    ppo = registry.get("ppo")
    setup = make_setup(ppo, "base", "tiny", make_params("nominal"), 4)
    params, extras, curves = train_agent(ppo, setup, "base", f"{out}/run", print)
    if sharding.is_writer():
        named = {"['policy_params']" + jax.tree_util.keystr(path): np.asarray(x)
                 for path, x in jax.tree_util.tree_flatten_with_path(params)[0]}
        np.savez(f"{out}/two-processes.npz", **named,
                 **{"['metrics']['episode_return']": curves["episode_return"]})
    print("devices:", extras["train_devices"])
""")


def run_python(script: str, *args) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": ""}
    return subprocess.Popen([sys.executable, "-c", script, *map(str, args)], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def finish(*processes: subprocess.Popen, timeout: int = 1200) -> list:
    """Each process's output once all have ended; every one is killed if any fails or hangs."""
    try:
        outputs = [p.communicate(timeout=timeout)[0] for p in processes]
    finally:
        for p in processes:
            p.kill()  # no-op once it has exited
    for i, (p, output) in enumerate(zip(processes, outputs)):
        assert p.returncode == 0, f"process {i}:\n{output[-3000:]}"
    return outputs


def load(path) -> dict:
    with np.load(path) as data:
        return {name: data[name] for name in data.files}


def first(leaves: dict, n: int) -> dict:
    return {name: x[:n] for name, x in leaves.items()}


def assert_bitwise(a: dict, b: dict):
    assert sorted(a) == sorted(b)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], strict=True, err_msg=name)


# Seeds x devices per algorithm over a mesh: 4 x 4 and 2 x 2 are two compilations (3 x 4 reuses
# 4 x 4's); 4 x 1 (one more) for PPO only.
MESH_RUNS = {"ppo": ("4x4", "3x4", "2x2", "4x1"), "sac": ("4x4", "3x4", "2x2"),
             "tdmpc2": ("4x4", "3x4", "2x2")}
# In blocks of 1: one compilation per device, 4 in all (1 and 2 devices reuse 4's first ones).
BLOCK_RUNS = ("4x1b1", "4x2b1", "4x4b1")


def start_training(out, name: str, runs):
    """A subprocess training ``name``'s tiny preset as ``runs`` says, saving into out/name."""
    (out / name).mkdir()
    return run_python(TRAIN, name, out / name, *runs), out / name


def trained_runs(started) -> dict:
    """``{run: {leaf: array}}`` of a `start_training` subprocess, once it has finished."""
    process, folder = started
    finish(process)
    return {path.stem: load(path) for path in folder.glob("*.npz")}


def train_one(out, name: str, runs) -> dict:
    return trained_runs(start_training(out, name, runs))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Every algorithm over a mesh as `MESH_RUNS` says, two subprocesses at a time on 2 cores:
    ``{name: {run: {leaf: array}}}``."""
    out, results = tmp_path_factory.mktemp("mesh"), {}
    for batch in (("ppo", "sac"), ("tdmpc2",)):
        started = {name: start_training(out, name, MESH_RUNS[name]) for name in batch}
        results.update({name: trained_runs(s) for name, s in started.items()})
    return results


@pytest.fixture(scope="module")
def ppo_in_blocks(tmp_path_factory):
    return train_one(tmp_path_factory.mktemp("blocks"), "ppo", BLOCK_RUNS)


def assert_same_bits_on_1_2_and_4_devices(runs: dict):
    assert runs["4x1b1"] and all(x.shape[0] == 4 for x in runs["4x1b1"].values())
    assert_bitwise(runs["4x1b1"], runs["4x2b1"])
    assert_bitwise(runs["4x1b1"], runs["4x4b1"])


@pytest.mark.slow
def test_blocks_give_the_same_bits_on_1_2_and_4_devices(ppo_in_blocks):
    """PPO, 4 seeds in blocks of 1 on 1, 2 and 4 devices: every parameter, metric and
    untrained evaluation identical (104 s unloaded on 2 cores; the default suite with it took
    1,007 s and, on a slower hour, 1,281 s, so it stays ``slow``: docs/scaling.md)."""
    assert_same_bits_on_1_2_and_4_devices(ppo_in_blocks)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sac", "tdmpc2"])
def test_blocks_give_the_same_bits_on_1_2_and_4_devices_for_sac_and_tdmpc2(tmp_path, name):
    """The same for SAC and TD-MPC2."""
    assert_same_bits_on_1_2_and_4_devices(train_one(tmp_path, name, BLOCK_RUNS))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ppo", "sac", "tdmpc2"])
def test_sharding_and_padding_change_no_bit_at_the_same_models_per_device(trained, name):
    """1 model per device: 4 seeds on 4 devices, 3 on 4 (one padding copy), 2 on 2."""
    four = trained[name]["4x4"]
    assert_bitwise(first(four, 3), trained[name]["3x4"])
    assert_bitwise(first(four, 2), trained[name]["2x2"])
    assert all(x.shape[0] == 3 for x in trained[name]["3x4"].values())  # padding dropped


@pytest.mark.slow
def test_other_models_per_device_agree_to_float_rounding_only(trained):
    """PPO's 4 seeds on 1 device (4 per device) against 4 devices (1 per device): XLA compiles
    the two differently (see the module docstring), so their rounding differs, and training
    amplifies it. Measured on this CPU: up to ~2e-5 absolute after its 8 iterations."""
    one, four = trained["ppo"]["4x1"], trained["ppo"]["4x4"]
    assert sorted(one) == sorted(four)
    for leaf in one:
        assert one[leaf].shape == four[leaf].shape and one[leaf].dtype == four[leaf].dtype
        np.testing.assert_allclose(one[leaf], four[leaf], rtol=1e-2, atol=1e-3,
                                   equal_nan=True, err_msg=leaf)


LATE_S = 40  # past the 30 s that gloo's set-up waits for a peer


@pytest.mark.slow
def test_two_processes_train_the_seeds_one_process_trains(ppo_in_blocks, tmp_path):
    """Two processes on the loopback address (gloo collectives), 2 devices each, train 4 PPO
    seeds in blocks of 1 through the sweeps' `train_agent`: process 0 ends with every seed,
    each process saving its own progress, bit for bit what one process on 4 devices trains.
    Process 1 starts `LATE_S` late, as one that compiles what process 0 loads from the cache
    does (a CI run failed so), and `sharding.meet` holds process 0 at the gather."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    outputs = finish(*(run_python(TWO_PROCESSES, i, port, tmp_path, LATE_S) for i in (0, 1)))
    assert "devices: 2 cpu device(s) x 2 host process(es), in blocks of 1 model(s)" in outputs[0]
    assert "[process 1/2]" in outputs[1]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "training-process0-of-2.npz", "training-process1-of-2.npz"]
    together = load(tmp_path / "two-processes.npz")
    one_process = ppo_in_blocks["4x4b1"]
    assert any(name.startswith("['policy_params']") for name in together)
    assert all(value.shape[0] == 4 for value in together.values())
    assert_bitwise(together, {name: one_process[name] for name in together})


def test_helpers_pad_place_and_split_blocks():
    tree = {"a": jnp.arange(6.0).reshape(3, 2), "b": jnp.array([1, 2, 3])}
    padded = sharding.pad(tree, 4)
    np.testing.assert_array_equal(padded["b"], [1, 2, 3, 3])
    np.testing.assert_array_equal(sharding.unpad(padded, 3)["a"], tree["a"])
    mesh = sharding.model_mesh()
    placed = sharding.shard_models(tree, mesh)
    assert placed["a"].shape == (sharding.padded_size(3, mesh.size), 2)
    assert placed["a"].sharding.spec == jax.sharding.PartitionSpec("models")
    assert sharding.padded_size(5, 4) == 8 and sharding.padded_size(8, 4) == 8
    assert sharding.process_block(5) == slice(0, 5)  # one process holds every model
    np.testing.assert_array_equal(sharding.gather_blocks(padded, 3)["b"], [1, 2, 3])
    assert sharding.describe() == f"{len(jax.local_devices())} cpu device(s) x 1 host process(es)"
    for bad in (0, len(jax.local_devices()) + 1, 1.5, True):
        with pytest.raises(ValueError, match=r"devices must be an integer from 1 to"):
            sharding.model_mesh(bad)
    with pytest.raises(ValueError, match=r"same number of models, got \[2, 3\]"):
        sharding.shard_models({"a": jnp.zeros(3), "b": jnp.zeros(2)}, mesh)


def test_block_placement_pads_maps_and_gathers_in_model_order():
    place = sharding.placement(1, block_size=2)
    assert isinstance(place, sharding.BlockPlacement)
    assert isinstance(sharding.placement(1), sharding.MeshPlacement)
    tree = {"a": jnp.arange(10.0).reshape(5, 2)}
    blocks = place.place(tree)
    assert [b["a"].shape for b in blocks] == [(2, 2)] * 3  # 5 models -> 6, one padding copy
    doubled = place.map(lambda t, k: {"a": t["a"] * k}, blocks, replicated=(2.0,))
    gathered = place.gather(doubled)
    np.testing.assert_array_equal(gathered["a"][:5], 2 * tree["a"])
    np.testing.assert_array_equal(gathered["a"][5], 2 * tree["a"][4])
    assert place.shapes(blocks)["a"].shape == (6, 2)
    first, second = place.split(place.map(lambda t: (t["a"], -t["a"]), blocks), 2)
    np.testing.assert_array_equal(place.gather(second), -place.gather(first))
    assert sharding.describe(block_size=2).endswith(", in blocks of 2 model(s)")
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match=r"block size must be a positive integer"):
            sharding.placement(1, block_size=bad)


def test_fewest_devices_hold_the_models_at_the_least_models_per_device():
    cases = {(5, 1): 1, (5, 2): 2, (5, 4): 3, (5, 8): 5, (1, 4): 1, (6, 4): 3, (8, 4): 4,
             (2, 16): 2}
    for (models, available), devices in cases.items():
        assert sharding.fewest_devices(models, available) == devices
        per_device = -(-models // available)
        assert -(-models // devices) == per_device  # no slower than every device
        assert -(-models // (devices - 1 or 1)) > per_device or devices == 1  # and no fewer
    local = len(jax.local_devices())
    assert sharding.model_mesh(models=1).size == 1
    assert sharding.model_mesh(models=5).size == sharding.fewest_devices(5, local)
    assert sharding.describe(models=1).startswith("1 cpu device(s)")


CPU_CORES = textwrap.dedent("""
    import json, sys
    import x8jax, experiments.__main__  # importing runs no JAX operation: the count is still open
    import jax
    from x8jax.agents import sharding
    asked = None if sys.argv[1] == "default" else int(sys.argv[1])
    got = sharding.use_cpu_cores(asked)
    jax.numpy.zeros(1).block_until_ready()  # JAX starts with that count
    again = sharding.use_cpu_cores(got)  # the same count once JAX has started: accepted
    try:
        sharding.use_cpu_cores(got + 1)
        error = None
    except ValueError as e:
        error = str(e)
    print(json.dumps({"got": got, "again": again, "devices": len(jax.devices()),
                      "default_after_start": sharding.use_cpu_cores(), "error": error,
                      "cores": sharding.usable_cores(),
                      "meshes": [sharding.model_mesh(models=m).size for m in (1, 2, 4, 5)],
                      "described": sharding.describe(models=4)}))
""")


def cpu_cores(argument, **env):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"} | env
    done = subprocess.run([sys.executable, "-c", CPU_CORES, argument], cwd=ROOT, env=env,
                          check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_use_cpu_cores_splits_the_cpu_before_jax_starts_and_refuses_after():
    three = cpu_cores("3")
    assert three["got"] == three["again"] == three["devices"] == 3
    assert three["default_after_start"] == 3  # the default leaves a started backend as it is
    assert "asked for 4, but the CPU has 3 device(s)" in three["error"]
    assert "started before it could be set" in three["error"]
    assert three["meshes"] == [1, 2, 2, 3]  # 4 models: 2 + 2, not 2 + 1 + 1 padded to 6
    assert three["described"].startswith("2 cpu device(s)")
    default = cpu_cores("default")
    assert default["got"] == default["devices"] == default["cores"]
    forced = cpu_cores("default", XLA_FLAGS="--xla_force_host_platform_device_count=2")
    assert forced["got"] == forced["devices"] == 2  # the user's XLA_FLAGS win
    assert "XLA_FLAGS forces the host device count" in forced["error"]
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match=r"cpu devices must be a positive integer"):
            sharding.use_cpu_cores(bad)
