"""The paper's evaluation protocol.

Per (controller, reference set, wind setting): 25 episodes of 2000 steps, episode k flying
target k, all episodes in one vmapped scan (and all trained seeds in one more vmap). Errors are
taken after each step. Avg RMSE = (roll RMSE + pitch RMSE) / 2 over all steps flown; actuation
fluctuation = mean |delta_t - delta_{t-1}| of the surface positions per episode, averaged over
episodes and over the two surfaces. An episode that leaves its bounds stops there: its steps up to
then count, and it is counted in ``n_out_of_bounds`` (the paper reran such episodes; we report
them).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from x8jax.task.env import AttitudeEnv, EnvParams
from x8jax.task.policies import Policy
from x8jax.task.scenarios import fixed_target
from x8jax.task.targets import targets_rad


@struct.dataclass
class Trajectory:
    """Per-step records of a batch of episodes, shapes (episodes, steps, ...)."""

    attitude: jnp.ndarray  # (.., 2) phi, theta [rad]
    target: jnp.ndarray  # (.., 2)
    surfaces: jnp.ndarray  # (.., 2) aileron, elevator positions [rad]
    action: jnp.ndarray  # (.., 2)
    alive: jnp.ndarray  # (..,) True while the episode is still in bounds
    out_of_bounds: jnp.ndarray  # (..,) True on the step it left them


def trajectory_record(obs, state, action, info, alive) -> Trajectory:
    """A step's `Trajectory` entry from the step's observation, new state, action and info,
    and whether the episode was still in bounds before it."""
    return Trajectory(attitude=obs[:2], target=state.target, surfaces=info["surfaces"],
                      action=action, alive=alive, out_of_bounds=info["out_of_bounds"] & alive)


def rollout_episode(policy: Policy, policy_params, env_params: EnvParams, key, num_steps: int,
                    env: AttitudeEnv = AttitudeEnv(), normals=None, turbulence=None,
                    record=trajectory_record):
    """One episode of ``num_steps`` steps (no auto-reset): (the state it ended in, the records).

    It ends on its last step or on the step that left its bounds; steps after an exit are flown
    on but masked. ``normals`` (num_steps, 4) drive the turbulence instead of draws from ``key``,
    and ``turbulence`` (6,) is the filter state to start from (see `AttitudeEnv.reset`): what a
    replay of given random numbers needs. ``record`` makes each step's entry from
    ``(obs, state, action, info, alive)``: a `Trajectory` by default, more for a replay
    (`x8jax.visual.flight.flight_record`).
    """
    key_reset, key_policy, key_steps = jax.random.split(key, 3)
    obs, state = env.reset(key_reset, env_params, turbulence)
    policy_state = policy.init(key_policy)

    def one_step(carry, xs):
        obs, state, end, policy_state, alive = carry
        step_key, step_normals = xs
        k_act, k_env = jax.random.split(step_key)
        action, policy_state = policy.act(policy_params, policy_state, obs, k_act)
        obs, state, _, _, truncated, info = env.step_env(k_env, state, action, env_params,
                                                         step_normals)
        end = jax.tree.map(lambda new, old: jnp.where(alive, new, old), state, end)
        entry = record(obs, state, action, info, alive)
        return (obs, state, end, policy_state, alive & ~info["out_of_bounds"]), entry

    carry = (obs, state, state, policy_state, jnp.asarray(True))
    xs = (jax.random.split(key_steps, num_steps), normals)
    (_, _, end, _, _), traj = jax.lax.scan(one_step, carry, xs)
    return end, traj


def rollout(policy: Policy, policy_params, env_params: EnvParams, key, num_steps: int,
            env: AttitudeEnv = AttitudeEnv(), normals=None, turbulence=None,
            record=trajectory_record) -> Trajectory:
    """The records (a Trajectory by default) of `rollout_episode`."""
    return rollout_episode(policy, policy_params, env_params, key, num_steps, env, normals,
                           turbulence, record)[1]


def rollout_targets(policy: Policy, policy_params, env_params: EnvParams, targets, key,
                    num_steps: int, record=trajectory_record) -> Trajectory:
    """Episodes flying each of ``targets`` (n, 2) [rad], vmapped: shapes (n, steps, ...)."""
    def one(target, k):
        return rollout(policy, policy_params, fixed_target(env_params, target), k, num_steps,
                       record=record)
    keys = jax.random.split(key, targets.shape[0])
    return jax.vmap(one)(jnp.asarray(targets, env_params.target_low.dtype), keys)


def episode_metrics(traj: Trajectory, initial_surfaces=None):
    """Squared-error sums, step counts and fluctuations per episode of an (n, steps) batch."""
    mask = traj.alive & ~traj.out_of_bounds
    err = jnp.where(mask[..., None], traj.target - traj.attitude, 0.0)
    surfaces = traj.surfaces
    if initial_surfaces is None:
        initial_surfaces = jnp.zeros_like(surfaces[:, :1])
    previous = jnp.concatenate([initial_surfaces, surfaces[:, :-1]], axis=1)
    change = jnp.where(mask[..., None], jnp.abs(surfaces - previous), 0.0)
    steps = jnp.maximum(mask.sum(axis=1), 1)
    return {
        "sq_err": (err**2).sum(axis=1),  # (n, 2)
        "steps": mask.sum(axis=1),  # (n,)
        "fluct": change.sum(axis=1) / steps[:, None],  # (n, 2)
        "out_of_bounds": traj.out_of_bounds.any(axis=1),  # (n,)
    }


def summarize_episodes(m) -> dict:
    """Protocol metrics of one controller on one reference set from `episode_metrics` output."""
    total_steps = jnp.maximum(m["steps"].sum(), 1)
    roll_rmse, pitch_rmse = jnp.sqrt(m["sq_err"].sum(axis=0) / total_steps)
    return {"rmse": (roll_rmse + pitch_rmse) / 2, "roll_rmse": roll_rmse,
            "pitch_rmse": pitch_rmse, "fluct": m["fluct"].mean(),
            "n_out_of_bounds": m["out_of_bounds"].sum()}


@functools.lru_cache(maxsize=None)
def make_evaluate(policy: Policy, num_steps: int = 2000):
    """A jitted ``evaluate(policy_params_batch, env_params, targets, key) -> per-seed metrics``.

    ``policy_params_batch`` has a leading seed axis; every seed flies every target with the same
    episode keys (so wind draws are common across seeds and controllers). Cached per policy, so
    new settings of the same shape reuse the compiled program.
    """
    def per_seed(policy_params, env_params, targets, key):
        traj = rollout_targets(policy, policy_params, env_params, targets, key, num_steps)
        return summarize_episodes(episode_metrics(traj))

    return jax.jit(jax.vmap(per_seed, in_axes=(0, None, None, None)))


@functools.lru_cache(maxsize=None)
def make_first_seed_rollout(policy: Policy, num_steps: int = 2000, record=trajectory_record):
    """A jitted ``rollout(policy_params_batch, env_params, targets, key) -> Trajectory``: the
    first seed of the batch flying each of ``targets``, as `rollout_targets` (the figures'
    trajectories; ``record`` as there). One program, cached per policy: flown eagerly, the
    reset alone compiled about 40 programs of one operation each."""
    def first_seed(policy_params_batch, env_params, targets, key):
        params = jax.tree.map(lambda x: x[0], policy_params_batch)
        return rollout_targets(policy, params, env_params, targets, key, num_steps, record)

    return jax.jit(first_seed)


def seed_statistics(per_seed: dict) -> dict:
    """Mean over seeds, the standard error of the mean (ddof 1; None for a single seed) and the
    per-seed values of the two headline metrics."""
    out = {}
    n = int(np.asarray(per_seed["rmse"]).shape[0])
    for name, values in per_seed.items():
        values = np.asarray(values, dtype=np.float64)
        if name == "n_out_of_bounds":
            out[name] = int(values.sum())
            continue
        out[name] = float(values.mean())
        if name in ("rmse", "fluct"):
            out[f"{name}_sem"] = (float(values.std(ddof=1) / math.sqrt(n)) if n > 1 else None)
            out[f"{name}_per_seed"] = [float(v) for v in values]
    out["n_seeds"] = n
    return out


def evaluate_policy(policy: Policy, policy_params_batch, env_params: EnvParams, refs: str,
                    key=None, num_steps: int = 2000, num_targets: int | None = None) -> dict:
    """Protocol metrics (mean and SEM across seeds) on one of the paper's reference sets, or on
    its first ``num_targets`` targets (a cheaper figure for side-by-side comparisons)."""
    key = jax.random.PRNGKey(0) if key is None else key
    targets = targets_rad(refs)
    if num_targets is not None and not 1 <= num_targets <= len(targets):
        raise ValueError(f"num_targets={num_targets!r}: expected 1 to {len(targets)} (the "
                         f"targets of {refs!r}) or None for all")
    per_seed = make_evaluate(policy, num_steps)(
        policy_params_batch, env_params, jnp.asarray(targets[:num_targets]), key)
    return seed_statistics(jax.device_get(per_seed))
