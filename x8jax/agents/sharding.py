"""The models' axis (seeds and hyperparameters) spread over devices and hosts with `jax.sharding`.

Every trainer runs one program over a batch of models that never interact: each model has its
own environments, replay and planner. So the batch axis is the only one to split, and nothing
crosses devices during training.

* One host: `model_mesh` is a one-axis `Mesh` (``"models"``) over the local devices;
  `shard_models` pads the batch to a multiple of the device count (repeating the last model) and
  places it with a `NamedSharding`; `host_loop.host_loop_programs` compiles the trainer's programs
  with that sharding, so each device trains its block of models; `unpad` drops the padding.
* Several hosts (``jax.distributed``): `process_block` gives each process a contiguous block of
  the models, which it trains on its own devices as above; `gather_blocks` puts the blocks back
  together on every process (one all-gather at the end), where process 0 (`is_writer`) writes.
  The processes train apart, so they reach the gather minutes apart (only process 0 writes
  JAX's compilation cache, so the others compile what it loads); `meet` holds them at a
  barrier of the coordination service first, whose timeout is ours (`MEET_TIMEOUT_S`), because
  the collective's own set-up gives up after 30 s.

Two placements, one host loop (`host_loop.run_training` sees only their ``mesh``, which its
programs are compiled for, and `place`, `map`, `split`, `join`, `gather`, `shapes`):

* `MeshPlacement` (the default): one SPMD program over the mesh, compiled once. A seed's bits
  depend on how many models each device holds, because XLA compiles a program per per-device
  shape (docs/scaling.md).
* `BlockPlacement` (``block_size`` B, the command line's ``--block-size``): the models are cut
  into blocks of B, and one unpartitioned program trains each block on a device in turn
  (blocks i, i + D, ... on device i; one host thread per device, so the devices run side by
  side). Every block runs the same compiled program whatever the device count, so results are
  bit-identical on 1, 2, 4, ... devices and across processes at the same B; the price is one
  compilation per device used.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "models"
_default_devices = None  # the command line's --devices; None: every local device
_default_block_size = None  # the command line's --block-size; None: `MeshPlacement`
MEET_TIMEOUT_S = 6 * 3600  # a process that dies fails the barrier at once (its heartbeat stops)
_meetings = 0  # every process meets in the same order, so the count names each barrier alike


def set_default_devices(num_devices: int | None) -> None:
    """The local devices `model_mesh` uses when given none (the command line's ``--devices``)."""
    global _default_devices
    model_mesh(num_devices)  # checks the count
    _default_devices = num_devices


def set_default_block_size(block_size: int | None) -> None:
    """The block size `placement` uses when given none (the command line's ``--block-size``);
    None: one SPMD program over the mesh."""
    global _default_block_size
    _default_block_size = check_block_size(block_size)


def check_block_size(block_size):
    if block_size is not None and (isinstance(block_size, bool) or not isinstance(
            block_size, (int, np.integer)) or block_size < 1):
        raise ValueError(f"block size must be a positive integer (models per block) or None, "
                         f"got {block_size!r}")
    return block_size


def fewest_devices(models: int, available: int) -> int:
    """The fewest of ``available`` devices that hold ``models`` models at the least models per
    device: 5 models on 2 devices -> 2 (3 each, one padding copy), on 4 -> 3 (2 each), on 8 ->
    5 (1 each). Devices beyond that would only hold padding."""
    per_device = -(-models // available)
    return -(-models // per_device)


def model_mesh(num_devices: int | None = None, models: int | None = None) -> Mesh:
    """A one-axis mesh over the first ``num_devices`` local devices (default: the
    `set_default_devices` count, else `fewest_devices` for ``models``, else all of them)."""
    local = jax.local_devices()
    num_devices = _default_devices if num_devices is None else num_devices
    if num_devices is None:
        num_devices = len(local) if models is None else fewest_devices(models, len(local))
    if isinstance(num_devices, bool) or not isinstance(num_devices, (int, np.integer)) or not (
            1 <= num_devices <= len(local)):
        raise ValueError(f"devices must be an integer from 1 to {len(local)} (the local "
                         f"{local[0].platform} devices), got {num_devices!r}")
    return Mesh(np.array(local[:num_devices]), (AXIS,))


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity mask where the OS has one)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def use_cpu_cores(count: int | None = None) -> int:
    """Give JAX's CPU backend ``count`` devices (default: `usable_cores`), before JAX starts.

    XLA runs one CPU device's program on about one core when its operations are small (SAC's
    32-32 networks, PPO's minibatches), so one device per core trains the models' blocks side
    by side: on 2 cores SAC `fast` 1.6-1.7x and PPO `paper` 1.25-1.6x as fast (docs/scaling.md).
    Returns the CPU device count now in effect. If JAX has already started, or
    ``XLA_FLAGS`` sets ``--xla_force_host_platform_device_count``, an explicit ``count`` that
    differs from it raises ValueError and the default leaves it as it is. GPU and TPU hosts
    train on their accelerators, not the CPU backend's devices (not measured here: no GPU)."""
    if count is not None and (isinstance(count, bool) or not isinstance(count, (int, np.integer))
                              or count < 1):
        raise ValueError(f"cpu devices must be a positive integer, got {count!r}")
    forced = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
    wanted = usable_cores() if count is None else int(count)
    if not forced:
        try:
            jax.config.update("jax_num_cpu_devices", wanted)
            return wanted
        except RuntimeError:  # the backends have started: their count stands
            pass
    have = len(jax.devices("cpu"))
    if count is not None and have != wanted:
        why = ("XLA_FLAGS forces the host device count" if forced
               else "JAX's backends started before it could be set")
        raise ValueError(f"cpu devices: asked for {wanted}, but the CPU has {have} device(s) "
                         f"here ({why}); set it before any JAX operation runs")
    return have


def model_shardings(mesh: Mesh) -> tuple:
    """(the models' axis split over ``mesh``, a replicated value such as an iteration index)."""
    return NamedSharding(mesh, PartitionSpec(AXIS)), NamedSharding(mesh, PartitionSpec())


def padded_size(n: int, multiple: int) -> int:
    """``n`` rounded up to a multiple of ``multiple``."""
    return -(-n // multiple) * multiple


def pad(tree, size: int):
    """Every leaf's leading axis (models) padded to ``size`` with copies of its last model: a
    padding model trains like a real one, so it can never be the one to fail."""
    def one(x):
        n = x.shape[0]
        return x if n == size else x[jnp.minimum(jnp.arange(size), n - 1)]
    return jax.tree.map(one, tree)


def unpad(tree, n: int):
    """The first ``n`` models of every leaf: the results without the padding."""
    return jax.tree.map(lambda x: x if x.shape[0] == n else x[:n], tree)


def shard_models(tree, mesh: Mesh):
    """``tree`` (leading axis: models) padded to a multiple of the mesh's devices and placed on
    them, a block of models per device."""
    n = {x.shape[0] for x in jax.tree.leaves(tree)}
    if len(n) > 1:
        raise ValueError(f"every leaf needs the same number of models, got {sorted(n)}")
    if not n:
        return tree
    models, _ = model_shardings(mesh)
    return jax.device_put(pad(tree, padded_size(n.pop(), mesh.size)), models)


def unpadded_like(tree, n: int):
    """Shapes and dtypes of ``tree``'s first ``n`` models (what `unpad` would give)."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct((n,) + x.shape[1:], x.dtype), tree)


def process_count() -> int:
    return jax.process_count()


def is_writer() -> bool:
    """True on the one process that writes records and checkpoints (process 0)."""
    return jax.process_index() == 0


def process_block(n: int) -> slice:
    """This process's contiguous block of ``n`` models, ``ceil(n / processes)`` long (the last
    blocks may run past ``n``: `pad` fills them, `gather_blocks` drops them)."""
    size = padded_size(n, process_count()) // process_count()
    return slice(jax.process_index() * size, (jax.process_index() + 1) * size)


def block_of(tree, n: int):
    """This process's block of ``tree``'s ``n`` models, padded to the block's length."""
    block = process_block(n)
    padded = pad(tree, padded_size(n, process_count()))
    return jax.tree.map(lambda x: x[block], padded)


def meet(name: str) -> None:
    """Wait until every process of a `jax.distributed` group has come here (no-op alone), for
    up to `MEET_TIMEOUT_S`: before a collective, which would give up after 30 s on a process
    still training or compiling, and before decisions every process must take alike."""
    global _meetings
    if process_count() == 1:
        return
    from jax._src import distributed  # its client is JAX's own way to a barrier
    _meetings += 1
    distributed.global_state.client.wait_at_barrier(f"x8jax {_meetings}: {name}",
                                                    timeout_in_ms=MEET_TIMEOUT_S * 1000)


def gather_blocks(tree, n: int):
    """Every process's block of models (``tree`` is this process's), concatenated in process
    order on every process as numpy arrays, without the padding. One process: on the host."""
    if process_count() == 1:
        return unpad(jax.device_get(tree), n)
    meet("gather the trained blocks")
    from jax.experimental import multihost_utils
    return unpad(multihost_utils.process_allgather(tree, tiled=True), n)


def describe(num_devices: int | None = None, block_size: int | None = None,
             models: int | None = None) -> str:
    """How many devices and hosts ``models`` models (default: any number) are split over, for
    setups and reports."""
    block_size = _default_block_size if block_size is None else check_block_size(block_size)
    mesh = model_mesh(num_devices, _units(models, block_size))
    blocks = "" if block_size is None else f", in blocks of {block_size} model(s)"
    return (f"{mesh.size} {mesh.devices.flat[0].platform} device(s) x {process_count()} host "
            f"process(es){blocks}")


@dataclasses.dataclass(frozen=True)
class MeshPlacement:
    """The models' axis split over ``mesh``: a placed tree is one tree of global arrays."""

    mesh: Mesh

    def place(self, tree):
        return shard_models(tree, self.mesh)

    def map(self, fn, *placed, replicated=()):
        """``fn(*placed, *replicated)``: ``fn`` is one of `programs`' (or any vmapped
        function), so the models stay where they are."""
        return fn(*placed, *replicated)

    def split(self, placed, parts: int):
        """A placed tuple of ``parts`` outputs as ``parts`` placed values."""
        return tuple(placed)

    def join(self, *placed):
        """Placed values as one placed tuple (`split`'s inverse)."""
        return placed

    def gather(self, placed):
        """Every model's rows, padding included (global arrays: nothing moves)."""
        return placed

    def shapes(self, placed):
        return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), placed)


@dataclasses.dataclass(frozen=True)
class BlockPlacement:
    """Blocks of ``block_size`` models, block i on ``devices[i % len(devices)]``: a placed tree
    is the list of the blocks' trees. `map` runs a function on every block from one host thread
    per device, which compiles (once per device) and dispatches there."""

    devices: tuple
    block_size: int
    mesh = None  # no mesh: each block's program is compiled unpartitioned, where its inputs lie

    def place(self, tree):
        n = {x.shape[0] for x in jax.tree.leaves(tree)}
        if len(n) != 1:
            raise ValueError(f"every leaf needs the same number of models, got {sorted(n)}")
        size, b = padded_size(n.pop(), self.block_size), self.block_size
        padded = pad(tree, size)
        return [jax.device_put(jax.tree.map(lambda x: x[i * b:(i + 1) * b], padded),
                               self.devices[i % len(self.devices)]) for i in range(size // b)]

    def map(self, fn, *placed, replicated=()):
        """``[fn(*block_args, *replicated) for each block]``, the blocks of device d in order on
        d's thread."""
        blocks = list(zip(*placed))
        per_device = len(self.devices)

        def run_device(d):
            return [(i, fn(*blocks[i], *replicated)) for i in range(d, len(blocks), per_device)]

        with concurrent.futures.ThreadPoolExecutor(min(per_device, len(blocks))) as pool:
            done = [pair for part in pool.map(run_device, range(min(per_device, len(blocks))))
                    for pair in part]
        return [out for _, out in sorted(done, key=lambda pair: pair[0])]

    def split(self, placed, parts: int):
        return tuple([out[k] for out in placed] for k in range(parts))

    def join(self, *placed):
        return [tuple(blocks) for blocks in zip(*placed)]

    def gather(self, placed):
        """Every model's rows, padding included, as host (numpy) arrays in model order."""
        blocks = jax.device_get(placed)
        return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *blocks)

    def shapes(self, placed):
        return jax.tree.map(lambda *xs: jax.ShapeDtypeStruct(
            (sum(x.shape[0] for x in xs),) + xs[0].shape[1:], xs[0].dtype), *placed)


def placement(num_devices: int | None = None, block_size: int | None = None,
              models: int | None = None):
    """`MeshPlacement` over ``num_devices`` local devices (default: `model_mesh`'s for
    ``models``), or `BlockPlacement` on them when a ``block_size`` is given (default:
    `set_default_block_size`'s)."""
    block_size = _default_block_size if block_size is None else check_block_size(block_size)
    if block_size is None:
        return MeshPlacement(model_mesh(num_devices, models))
    return BlockPlacement(tuple(model_mesh(num_devices, _units(models, block_size)).devices.flat),
                          block_size)


def _units(models: int | None, block_size: int | None) -> int | None:
    """What the devices hold one or more of: the models, or their blocks of ``block_size``."""
    return models if models is None or block_size is None else -(-models // block_size)
