"""Replay the paper's evaluation randomness: its seeds, directions and JSBSim turbulence stream.

The paper evaluated one controller on one reference set over the levels off, light, moderate,
severe in a single process (``../shared/reference/wind-fidelity.md``). Episode k of a level
flies target k after a reset with seed ``seeds[k]`` (the first reset of every level uses
``seeds[0]``), and that seed decides:

* the directions, from ``numpy.random.default_rng(seed)``: ``uniform(-1, 1, size=3)``
  normalised, first the constant wind's (when the scenario has one: the turbulence scenario's
  light wind), then one at each gust start (the gusts scenario's two gusts);
* the turbulence normals, from JSBSim's generator (`validation.jsbsim_rng`), positioned by the
  ``protocol``: ``"reseed"`` (the reset writes ``simulation/randomseed = seed``, so the episode
  flies ``turbulence_normals(seed, steps, skipped_frames=1)``) or ``"continuous"`` (one stream
  from seed 0 for the whole process: each reset's ``run_ic`` takes 4 normals and each frame 4,
  while the turbulence is active, including the reset that follows a level's last episode).

JSBSim 1.1.13 never reset its turbulence filters, so the filter state runs on from episode to
episode and level to level: zero at the very start, frozen through "off" (nothing is drawn). An
episode that leaves its bounds is flown again with the same seed from the filter state it
ended in, as the paper deleted and reflew such episodes, up to ``max_attempts`` attempts; one
still out of bounds then counts as `x8jax.task.evaluate` counts it.

The filters' airspeed follows the settings: by default (``turbulence_airspeed="true"``) JSBSim
1.1.13's, the previous frame's true airspeed with the turbulence in it, which
``check_jsbsim_1113.py`` confirms by replaying 1.1.13's filters exactly. (With JSBSim 1.3's
airspeed, relative to the steady wind and gust, the replay of severe turbulence lands up to
11 % above the paper; with 1.1.13's, within 2 % at every level.)

The host builds each level's per-episode inputs with numpy; one jitted program per level scans
the episodes, carrying the filter state (and the stream position), vmapped over the policy's
seed axis as `x8jax.task.evaluate.make_evaluate`.
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from x8jax.task.env import EnvParams
from x8jax.task.evaluate import episode_metrics, rollout_episode, seed_statistics, summarize_episodes
from x8jax.task.policies import Policy
from x8jax.task.scenarios import MIX_SCENARIOS, fixed_target, make_params
from x8jax.task.targets import targets_rad
from x8jax.sim.wind import LEVELS
from validation.jsbsim_rng import NORMALS_PER_FRAME, NORMALS_PER_RUN_IC, JSBSimNormals

PROTOCOLS = ("reseed", "continuous")
SEEDS_PATH = Path(__file__).resolve().parents[2] / "shared/reference/paper-eval-jsbsim-seeds.npy"
CONTINUE = -1  # an episode start that continues the stream instead of re-seeding it
TURBULENCE_CHANNELS = 6


def paper_seeds(path=SEEDS_PATH) -> np.ndarray:
    """The paper's evaluation reset seeds (26 int64)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: the paper's evaluation seeds (paper-eval-jsbsim-"
                                "seeds.npy from the shared reference) are not there")
    return np.load(path)


def cube_direction(rng: np.random.Generator) -> np.ndarray:
    """The paper's random direction: a point uniform in [-1, 1]^3, normalised."""
    v = rng.uniform(-1.0, 1.0, size=3)
    return v / np.linalg.norm(v)


def episode_directions(params: EnvParams, seed: int):
    """(steady (3,), gusts (gusts, 3)) directions of the reset with ``seed``, drawn in the
    paper's order; zero rows where the scenario has no constant wind or no gusts."""
    rng = np.random.default_rng(int(seed))
    steady = (cube_direction(rng) if float(params.wind.steady_speed[1]) > 0 else np.zeros(3))
    gusts = np.zeros((params.wind.gust_steps.shape[0], 3))
    if params.gusts:
        gusts = np.stack([cube_direction(rng) for _ in gusts])
    return steady, gusts


@struct.dataclass
class Episodes:
    """One level's per-episode inputs, leading axis the episode."""

    target: jnp.ndarray  # (E, 2) [rad]
    steady_direction: jnp.ndarray  # (E, 3)
    gust_direction: jnp.ndarray  # (E, gusts, 3)
    stream_start: jnp.ndarray  # (E,) int: where the reset's seed starts the stream, or CONTINUE


def paper_stream(protocol: str, seeds, num_episodes: int, num_steps: int, active_levels: int,
                 max_attempts: int):
    """(normals, stream_start): the JSBSim normals the levels can draw, and per episode where
    its reset puts the stream.

    ``"reseed"``: seed k's own stream for each episode (the same for every level; a rerun
    starts it again). ``"continuous"``: seed 0's stream, long enough for ``active_levels``
    turbulent levels of ``max_attempts`` attempts per episode.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; choose one of {PROTOCOLS}")
    episode = NORMALS_PER_RUN_IC + NORMALS_PER_FRAME * num_steps
    if protocol == "reseed":
        normals = [JSBSimNormals(seed).normals(episode) for seed in seeds[:num_episodes]]
        return np.concatenate(normals), np.arange(num_episodes) * episode
    per_level = max_attempts * num_episodes * episode + NORMALS_PER_RUN_IC  # + the last reset
    return (JSBSimNormals(0).normals(max(active_levels, 1) * per_level),
            np.full(num_episodes, CONTINUE))


def level_episodes(params: EnvParams, seeds, targets, stream_start) -> Episodes:
    """The level's targets, directions and stream starts, episode k with ``seeds[k]``."""
    directions = [episode_directions(params, seed) for seed in seeds[:len(targets)]]
    dtype = params.target_low.dtype
    return Episodes(target=jnp.asarray(targets, dtype),
                    steady_direction=jnp.asarray(np.stack([d[0] for d in directions]), dtype),
                    gust_direction=jnp.asarray(np.stack([d[1] for d in directions]), dtype),
                    stream_start=jnp.asarray(stream_start, jnp.int32))


def episode_params(params: EnvParams, target, steady_direction, gust_direction) -> EnvParams:
    """``params`` with the episode's target and wind directions fixed."""
    wind = params.wind.replace(steady_direction=steady_direction, gust_direction=gust_direction)
    return fixed_target(params.replace(wind=wind), target)


@functools.lru_cache(maxsize=None)
def make_replay_level(policy: Policy, num_steps: int = 2000, max_attempts: int = 3):
    """A jitted ``replay(policy_params_batch, env_params, episodes, normals, turbulence,
    position, key)`` flying one level's episodes in order, vmapped over the seed axis of
    ``policy_params_batch``, ``turbulence`` (seeds, 6) and ``position`` (seeds,).

    Returns per seed: ``summary`` (`summarize_episodes`), ``episodes`` (`episode_metrics`),
    ``turbulence_start`` / ``turbulence_end`` (E, 6) per episode's counted attempt,
    ``attempts`` (E,), and the filter state and stream position the level leaves.
    """
    if max_attempts < 1:
        raise ValueError(f"max_attempts must be >= 1, got {max_attempts}")
    frame_normals = NORMALS_PER_FRAME * num_steps

    def per_seed(policy_params, env_params, episodes, normals, turbulence, position, key):
        drawing = env_params.turbulence  # static: nothing is drawn without turbulence

        def attempt(xi, position, start, params, key):
            at = jnp.where(start == CONTINUE, position, start)
            frames = jax.lax.dynamic_slice(normals, (at + NORMALS_PER_RUN_IC,), (frame_normals,))
            end, traj = rollout_episode(policy, policy_params, params, key, num_steps,
                                        normals=frames.reshape(num_steps, NORMALS_PER_FRAME),
                                        turbulence=xi)
            drawn = NORMALS_PER_RUN_IC + NORMALS_PER_FRAME * traj.alive.sum(dtype=jnp.int32)
            return end.sim.wind.turbulence, at + drawn if drawing else position, traj

        def episode(carry, xs):
            xi, position = carry
            inputs, key = xs
            params = episode_params(env_params, inputs.target, inputs.steady_direction,
                                    inputs.gust_direction)

            def fly(xi, position, n):
                return attempt(xi, position, inputs.stream_start, params,
                               jax.random.fold_in(key, n))

            def again(c):
                n, traj = c[3], c[4]
                return (n == 0) | ((n < max_attempts) & traj.out_of_bounds.any())

            def fly_again(c):  # from the state the last attempt ended in
                _, xi, position, n, _ = c
                xi_end, position, traj = fly(xi, position, n)
                return xi, xi_end, position, n + 1, traj

            shapes = jax.eval_shape(fly, xi, position, 0)[2]
            no_traj = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
            xi_start, xi_end, position, n, traj = jax.lax.while_loop(
                again, fly_again, (xi, xi, position, 0, no_traj))
            return (xi_end, position), (traj, xi_start, xi_end, n)

        keys = jax.random.split(key, episodes.target.shape[0])
        (xi, position), (trajs, xi_start, xi_end, attempts) = jax.lax.scan(
            episode, (turbulence, position), (episodes, keys))
        metrics = episode_metrics(trajs)
        return {"summary": summarize_episodes(metrics), "episodes": metrics,
                "turbulence_start": xi_start, "turbulence_end": xi_end, "attempts": attempts,
                "turbulence": xi, "position": position + NORMALS_PER_RUN_IC * drawing}

    return jax.jit(jax.vmap(per_seed, in_axes=(0, None, None, None, 0, 0, None)))


def replay(policy: Policy, policy_params_batch, scenario: str, refs: str, key, *,
           levels=LEVELS, protocol: str = "reseed", seeds=None, num_episodes: int = 25,
           num_steps: int = 2000, max_attempts: int = 3, **overrides) -> dict:
    """Protocol metrics per level (`seed_statistics`, plus ``n_reruns``) of the paper's
    evaluation replayed in order over ``levels``, each level's settings
    ``make_params(scenario, level, **overrides)``, from a fresh process (filter state zero).
    ``raw`` holds each level's device output (see `make_replay_level`)."""
    if scenario in MIX_SCENARIOS:
        raise ValueError(f"scenario {scenario!r} draws its level per reset; the paper evaluated "
                         f"fixed levels")
    if len(set(levels)) != len(levels):
        raise ValueError(f"levels must be distinct, got {levels}")
    seeds = paper_seeds() if seeds is None else np.asarray(seeds)
    targets = targets_rad(refs)
    if not 1 <= num_episodes <= min(len(targets), len(seeds) - 1):
        raise ValueError(f"num_episodes must be in 1 ... {min(len(targets), len(seeds) - 1)} "
                         f"(targets of {refs!r} and seeds), got {num_episodes}")
    params = {level: make_params(scenario, level, **overrides) for level in levels}
    active = sum(p.turbulence for p in params.values())
    normals, stream_start = paper_stream(protocol, seeds, num_episodes, num_steps, active,
                                         max_attempts)
    normals = jnp.asarray(normals, params[levels[0]].target_low.dtype)
    n_seeds = jax.tree.leaves(policy_params_batch)[0].shape[0]
    xi = jnp.zeros((n_seeds, TURBULENCE_CHANNELS), normals.dtype)
    position = jnp.zeros((n_seeds,), jnp.int32)
    fly_level = make_replay_level(policy, num_steps, max_attempts)
    out = {}
    for i, level in enumerate(levels):
        episodes = level_episodes(params[level], seeds, targets[:num_episodes], stream_start)
        raw = fly_level(policy_params_batch, params[level], episodes, normals, xi, position,
                        jax.random.fold_in(key, i))
        xi, position = raw["turbulence"], raw["position"]
        raw = jax.device_get(raw)
        out[level] = {**seed_statistics(raw["summary"]),
                      "n_reruns": int((raw["attempts"] - 1).sum()), "raw": raw}
    return out
