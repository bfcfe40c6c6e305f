"""``python -m experiments fly --policy PATH``: one trained policy flown on one setting.

PATH is a policy saved by the sweeps or `x8jax.agents.checkpoint.save_policy` (a directory
holding ``policy.json``) or one of the paper's PyTorch checkpoints (a ``.pt`` file, read
without torch). It flies the paper's protocol on a reference set (``--refs``: 25 targets x 2000
steps, every saved seed) or one target (``--target PHI THETA`` in degrees), prints the protocol
metrics, and writes into ``--out`` the trajectory of the first seed on the first target as a PNG
(roll and pitch with the ±5 deg band, the surfaces) and a CSV, and the metrics as JSON.

``video`` (``--video PATH``, .gif or .mp4) writes that flight as an animation (`x8jax.visual.render`,
``fps`` frames per second of flight); ``flightgear`` (``--flightgear HOST:PORT``) streams it
to FlightGear as native-FDM packets (`x8jax.visual.flightgear`), ``speed`` times real time.
``--set KEY=VALUE`` flies a saved policy with fields of its config changed, so one trained
TD-MPC2 model can be flown with other evaluation planners (``eval_max_std``, ``eval_action``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments import figures
from experiments.cli_args import config_fields, typed_value
from x8jax import make_params, targets_rad
from x8jax.task.evaluate import make_evaluate, seed_statistics
from x8jax.visual.flight import record_flight

CSV_COLUMNS = ("time_s", "phi", "theta", "phi_ref", "theta_ref", "aileron", "elevator")


def load_any_policy(path, settings=()) -> tuple:
    """``(policy, params batch, what it is)`` for a saved policy directory or a paper ``.pt``;
    ``settings`` (``--set KEY=VALUE`` items) change fields of a saved policy's config."""
    path = Path(path)
    if path.suffix == ".pt" and path.is_file():
        if settings:
            raise ValueError(f"--set {settings[0]!r}: a paper checkpoint has no config to change")
        from x8jax.interop.paper_checkpoints import load_paper_checkpoint
        policy, params, algo = load_paper_checkpoint(path)
        return policy, params, f"the paper's {algo} checkpoint {path}"
    if (path / "policy.json").is_file():
        from x8jax.agents import checkpoint
        saved = checkpoint.load_policy(str(path))
        if not settings:
            return saved.policy, saved.params, f"saved policy {path}"
        saved = checkpoint.load_policy(str(path), config_changes(saved.config, settings))
        return saved.policy, saved.params, f"saved policy {path} with {', '.join(settings)}"
    raise ValueError(f"--policy {path}: neither a saved policy directory (with policy.json) nor "
                     f"a .pt checkpoint of the paper")


def config_changes(config, settings) -> dict:
    """``--set KEY=VALUE`` items as fields of ``config``, each read as the field's type."""
    known, changes = config_fields(config), {}
    for item in settings:
        field, sep, text = item.partition("=")
        if not sep or field not in known:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY one of "
                             f"{', '.join(sorted(known))}")
        changes[field] = typed_value(item, known[field], text)
    return changes


def fly(policy_path, scenario: str = "nominal", level: str = "off", refs: str | None = "easy",
        target_deg=None, out_dir: str = "results/fly", key: int = 0, video: str | None = None,
        fps: float = 25.0, flightgear: str | None = None, speed: float = 1.0,
        settings=()) -> dict:
    """Fly, print and write as the module docstring says; returns the metrics."""
    from x8jax.visual import flightgear as fg
    from x8jax.visual import render
    if video is not None:
        render.check_video_path(video)  # before any flying
    if flightgear is not None:
        fg.parse_address(flightgear)
    policy, params, what = load_any_policy(policy_path, settings)
    env_params = make_params(scenario, level)
    targets = (np.deg2rad(np.asarray([target_deg], float)) if target_deg is not None
               else targets_rad(refs))
    targets = jnp.asarray(targets, env_params.target_low.dtype)
    per_seed = make_evaluate(policy)(params, env_params, targets, jax.random.PRNGKey(key))
    metrics = seed_statistics(jax.device_get(per_seed))
    setting = (f"{scenario}/{level}, " + (f"target {tuple(target_deg)} deg" if target_deg
                                          is not None else f"{refs} references"))
    print(f"{what} on {setting}: avg RMSE {metrics['rmse']:.4f} rad (roll "
          f"{metrics['roll_rmse']:.4f}, pitch {metrics['pitch_rmse']:.4f}), fluctuation "
          f"{metrics['fluct']:.5f} rad/step, out of bounds {metrics['n_out_of_bounds']}, "
          f"{metrics['n_seeds']} seed(s)")
    flight = record_flight(policy, params, env_params, targets[0], jax.random.PRNGKey(key))
    attitude, target, surfaces = (np.asarray(getattr(flight.trajectory, k))
                                  for k in ("attitude", "target", "surfaces"))
    dt = float(env_params.dt)
    time_s = dt * np.arange(1, attitude.shape[0] + 1)
    os.makedirs(out_dir, exist_ok=True)
    base = os.path.join(out_dir, "trajectory")
    np.savetxt(base + ".csv", np.column_stack([time_s, attitude, target, surfaces]),
               delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.6g")
    title = f"{Path(policy_path).name}: {setting}, first target, first seed"
    figures.trajectory(time_s, attitude, target, surfaces, base + ".png", title=title)
    with open(os.path.join(out_dir, "metrics.json"), "w") as f:
        json.dump({"policy": str(policy_path), "settings": list(settings),
                   "scenario": scenario, "level": level,
                   "refs": None if target_deg is not None else refs,
                   "target_deg": None if target_deg is None else list(target_deg), **metrics},
                  f, indent=1)
    print(f"wrote {base}.png, {base}.csv and {out_dir}/metrics.json")
    if video is not None:
        count = render.write_video(render.frames(flight, dt, fps, title), video, fps)
        print(f"wrote {video}: {count} frames at {fps:g} frames/s")
    if flightgear is not None:
        print(f"streaming to FlightGear at {flightgear}, {speed:g}x real time ...")
        sent = fg.stream(flight, flightgear, float(env_params.x8.surface_limit), dt,
                         speed=speed)
        print(f"sent {sent} native-FDM packets to {flightgear}")
    return metrics
