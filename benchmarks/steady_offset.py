"""Where a controller's RMSE comes from: the step response, or a steady offset while it holds.

``python -m benchmarks.steady_offset [--policy RUN/policy ...] [--paper-agents ALGO/VARIANT ...]
[--prior] [--refs easy] [--hold-from 5] [--eval-key 0]`` flies the PID, each saved policy (a
sweep's ``runs/<run>/policy`` directory; ``--prior`` flies a TD-MPC2 policy's prior alone) and
each of the paper's own agents named (``sac/base``: its checkpoints in ``../shared/paper-models``)
on one no-wind reference set and splits each episode's error by time: the first 2 s, 2 s to
``--hold-from``, and the rest, where the target is held. In the held part the error is split
again into each episode's mean (the steady offset) and the spread around it, and the RMSE is
recomputed with the offset removed: what the controller would fly with integral action
(docs/results/2026-12-21-tdmpc2-log.md, "Where `fast` loses to the PID"). A second line per
controller splits by the
target's side (roll target right or left). The airframe and the task are symmetric, so the
sides differ only by their targets, which the PID's line shows, and by the controller
(docs/sac.md, "Hard's gap by side").
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from experiments.paper_agents import default_models_dir
from x8jax import PID, PIDGains, make_params
from x8jax.agents import tdmpc2
from x8jax.agents.checkpoint import load_policy
from x8jax.interop.paper_checkpoints import load_paper_agents
from x8jax.task.evaluate import rollout_targets
from x8jax.task.targets import REFERENCE_SETS, targets_rad

STEPS, DT = 2000, 0.01  # the protocol's episodes: 20 s at 100 Hz
RESPONSE_STEPS = 200  # the first 2 s


def error_split(errors: np.ndarray, hold_from: int) -> dict:
    """Per axis (roll, pitch) of ``errors`` (episodes, steps, 2): RMSE, the mean square per step
    in the response, middle and held windows, the held part's offset and spread (rms over
    episodes) and the RMSE with each episode's held offset removed."""
    held = errors[:, hold_from:]
    offset = held.mean(axis=1, keepdims=True)
    without = errors.copy()
    without[:, hold_from:] = held - offset
    windows = (slice(0, RESPONSE_STEPS), slice(RESPONSE_STEPS, hold_from), slice(hold_from, None))
    return {
        "rmse": np.sqrt(np.mean(errors**2, axis=(0, 1))),
        "mean_square": [np.mean(errors[:, w] ** 2, axis=(0, 1)) for w in windows],
        "offset": np.sqrt(np.mean(offset[:, 0] ** 2, axis=0)),
        "spread": np.sqrt(np.mean(held.var(axis=1), axis=0)),
        "rmse_without_offset": np.sqrt(np.mean(without**2, axis=(0, 1))),
    }


def side_split(errors: np.ndarray, right: np.ndarray) -> dict:
    """Per side of the roll target (``right``: a bool per episode of ``errors``), the RMSE and
    the first 2 s' RMSE, each roll / pitch."""
    return {side: {"rmse": np.sqrt(np.mean(errors[mask] ** 2, axis=(0, 1))),
                   "response_rmse": np.sqrt(np.mean(errors[mask, :RESPONSE_STEPS] ** 2,
                                                    axis=(0, 1)))}
            for side, mask in (("right", right), ("left", ~right))}


def flown_errors(policy, params_batch, refs: str, key) -> np.ndarray:
    """target - attitude (seeds x targets, steps, 2) of ``policy`` on ``refs``, no wind."""
    targets = jnp.asarray(targets_rad(refs))
    env_params = make_params("nominal")
    fly = jax.jit(jax.vmap(lambda p: rollout_targets(policy, p, env_params, targets, key, STEPS)))
    traj = jax.device_get(fly(params_batch))
    return np.asarray(traj.target - traj.attitude).reshape(-1, STEPS, 2)


def pair(v, f: str = ".4f") -> str:
    """A (roll, pitch) figure."""
    return f"{v[0]:{f}} / {v[1]:{f}}"


def report(label: str, split: dict, hold_from_s: float) -> str:
    """One line per controller: each figure as roll / pitch."""
    ms = ", ".join(pair(1e3 * v, ".2f") for v in split["mean_square"])
    return (f"{label}: RMSE roll / pitch {pair(split['rmse'])} (avg {split['rmse'].mean():.4f}); "
            f"mean square x1e-3 per window 0-2 s, 2-{hold_from_s:g} s, {hold_from_s:g}-20 s: "
            f"{ms}; held offset {pair(split['offset'])}, spread {pair(split['spread'])}; "
            f"without the offset {pair(split['rmse_without_offset'])} "
            f"(avg {split['rmse_without_offset'].mean():.4f})")


def side_report(label: str, sides: dict) -> str:
    """The `side_split` line of a controller."""
    return f"{label} by the roll target's side: " + "; ".join(
        f"{side}: RMSE roll / pitch {pair(split['rmse'])}, first 2 s "
        f"{pair(split['response_rmse'])}" for side, split in sides.items())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", action="append", default=[],
                        help="a saved policy directory (repeatable); the PID always flies")
    parser.add_argument("--paper-agents", action="append", default=[], metavar="ALGO/VARIANT",
                        help="also fly the paper's own agents, e.g. sac/base (repeatable)")
    parser.add_argument("--prior", action="store_true",
                        help="also fly each TD-MPC2 policy's prior alone, tanh(mean)")
    parser.add_argument("--refs", default="easy", choices=REFERENCE_SETS)
    parser.add_argument("--hold-from", type=float, default=5.0,
                        help="seconds after which the target counts as held")
    parser.add_argument("--eval-key", type=int, default=0)
    args = parser.parse_args(argv)
    if not RESPONSE_STEPS * DT < args.hold_from < STEPS * DT:
        parser.error(f"--hold-from {args.hold_from}: expected between {RESPONSE_STEPS * DT:g} "
                     f"and {STEPS * DT:g} s")
    hold_from = int(round(args.hold_from / DT))
    key = jax.random.PRNGKey(args.eval_key)
    flights = [("PID", PID, jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains()))]
    for path in args.policy:
        saved = load_policy(path)
        flights.append((path, saved.policy, saved.params))
        if args.prior:
            if not isinstance(saved.config, tdmpc2.TDMPC2Config):
                parser.error(f"--prior: {path} is not a TD-MPC2 policy")
            flights.append((f"{path} (prior alone)", tdmpc2.prior_policy(saved.config),
                            saved.params))
    for name in args.paper_agents:
        algo, _, variant = name.partition("/")
        try:
            policy, params, _ = load_paper_agents(default_models_dir(), algo, variant)
        except ValueError as error:
            parser.error(f"--paper-agents {name}: {error}")
        flights.append((f"the paper's {name}", policy, params))
    print(f"{args.refs}, no wind, evaluation key {args.eval_key}", flush=True)
    right = targets_rad(args.refs)[:, 0] > 0
    for label, policy, params in flights:
        errors = flown_errors(policy, params, args.refs, key)
        print(report(label, error_split(errors, hold_from), args.hold_from), flush=True)
        print(side_report(label, side_split(errors, np.tile(right, len(errors) // len(right)))),
              flush=True)


if __name__ == "__main__":
    main()
