"""What keeps a sweep's folder whole: one run at a time per ``--out`` (`folder_lock`), the
command that started it (`command_line`, recorded in the lock and printed to resume), and the
memory a sweep's runs need against what the device has (`run_footprints`, `check_memory`).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shlex
import sys

LOCK_NAME = ".run.lock"


def command_line(argv) -> str:
    """The command as typed (``argv`` None: this process's own), ready to paste into a shell."""
    words = sys.orig_argv if argv is None else [sys.executable, "-m", "experiments", *argv]
    return shlex.join(words)


def lock_holder(path: str) -> str:
    """Who holds the lock file at ``path``, as it recorded itself."""
    try:
        with open(path) as f:
            holder = json.load(f)
        return f"pid {holder['pid']}: {holder['command']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "a process that has not recorded itself yet"


@contextlib.contextmanager
def folder_lock(out_dir: str, command: str):
    """Hold an advisory lock (`fcntl.flock`) on ``out_dir/.run.lock`` while inside, recording
    this process's pid and ``command`` in it; the OS releases it when the process ends, however
    it ends. If another process holds it, raise ValueError at once naming the holder."""
    path = os.path.join(out_dir, LOCK_NAME)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"--out {out_dir} is in use by another run ({lock_holder(path)}); "
                             f"wait for it to end or choose another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "command": command}).encode())
        os.fsync(fd)
        yield
    finally:
        os.close(fd)


def run_footprints(runs, preset: str, seeds, overrides: dict) -> dict:
    """``{run: (models, Footprint)}`` for every trained run, from its config alone (traced, not
    compiled; runs whose state has the same shapes share one trace)."""
    from experiments.controllers import run_setup
    from x8jax.agents import registry
    from x8jax.agents.footprint import model_footprint
    from x8jax.agents.presets import seeds_for
    traced, out = {}, {}
    for r in runs:
        if not registry.get(r.controller).trained:
            continue
        controller, _, setup = run_setup(r, preset, 1, overrides)  # one model's footprint
        shapes = (r.controller, r.train_scenario, shape_config(setup.config))
        if shapes not in traced:
            trainer = controller.make_trainer(setup.config, setup.train_params)
            traced[shapes] = model_footprint(r.controller, trainer, setup.config)
        out[r] = (seeds_for(preset, controller, seeds), traced[shapes])
    return out


def shape_config(config):
    """``config`` with its hyperparameters at their defaults: their values (vmapped arrays)
    never change a state's shapes."""
    hyper = getattr(config, "hyper", None)
    return config if hyper is None else config.replace(hyper=type(hyper)())


def memory_needed(models: int, fp) -> tuple:
    """``(bytes, devices, platform)``: `footprint.run_bytes` of a run of ``models`` models placed
    as `sharding.placement` will place them (``--devices``, ``--block-size``)."""
    from x8jax.agents import sharding
    from x8jax.agents.footprint import run_bytes
    place = sharding.placement(models=models)
    devices = tuple(place.mesh.devices.flat) if place.mesh is not None else place.devices
    block_size = getattr(place, "block_size", None)
    platform = devices[0].platform
    return run_bytes(fp, models, len(devices), block_size, platform), len(devices), platform


def check_memory(footprints: dict) -> None:
    """Raise ValueError for the first run whose `memory_needed` exceeds what a device has
    (`footprint.available_bytes`), naming both numbers and the ways out."""
    import jax
    from x8jax.agents.footprint import available_bytes, format_bytes
    have, source = available_bytes(jax.local_devices()[0])
    for r, (models, fp) in footprints.items():
        need, devices, platform = memory_needed(models, fp)
        if need > have:
            raise ValueError(
                f"{r.controller}/{r.variant} needs about {format_bytes(need)} for {models} "
                f"model(s) on {devices} {platform} device(s) ({fp.describe()}), more "
                f"than the {format_bytes(have)} available ({source}): train fewer seeds "
                f"(--seeds), split them over more devices (--devices) or in smaller blocks "
                f"(--block-size), or pass --skip-memory-check to try anyway")
