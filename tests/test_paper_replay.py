"""The replay of the paper's evaluation randomness (validation/paper_replay.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from x8jax import PID, PIDGains, fixed_target, make_params, targets_rad
from x8jax.task.evaluate import episode_metrics, rollout_episode
from validation.jsbsim_rng import turbulence_normals
from validation.paper_replay import episode_directions, paper_seeds, paper_stream, replay

GAINS = jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains())
STEPS = 60
FLY = jax.jit(rollout_episode, static_argnums=(0, 4))
GUST_STEPS = (10, 30)  # both gusts inside a short episode


def unit(v):
    return v / np.linalg.norm(v)


def test_directions_follow_the_papers_draw_order():
    seed = int(paper_seeds()[3])
    draws = np.random.default_rng(seed).uniform(-1.0, 1.0, size=(3, 3))
    steady, gusts = episode_directions(make_params("gusts", "moderate"), seed)
    assert np.array_equal(steady, np.zeros(3))  # no constant wind: the gusts draw first
    np.testing.assert_allclose(gusts, [unit(draws[0]), unit(draws[1])], rtol=1e-15)
    steady, gusts = episode_directions(make_params("turbulence", "severe"), seed)
    np.testing.assert_allclose(steady, unit(draws[0]), rtol=1e-15)  # the light constant wind
    assert np.array_equal(gusts, np.zeros((2, 3)))


def test_reseed_stream_skips_the_run_ic_normals():
    seeds = paper_seeds()
    normals, start = paper_stream("reseed", seeds, 3, STEPS, 3, 1)
    for k in range(3):
        block = normals[start[k] + 4:start[k] + 4 + 4 * STEPS].reshape(STEPS, 4)
        assert np.array_equal(block, turbulence_normals(seeds[k], STEPS, skipped_frames=1))
    with pytest.raises(ValueError, match="'sequential'"):
        paper_stream("sequential", seeds, 3, STEPS, 3, 1)


def ordinary_episode(scenario, level, seed, target, normals=None, turbulence=np.zeros(6),
                     **overrides):
    """The same episode flown by `rollout_episode` from fresh settings."""
    steady, gusts = episode_directions(make_params(scenario, level, **overrides), seed)
    params = make_params(scenario, level, steady_direction=steady, gust_direction=gusts,
                         turbulence_start="zero", **overrides)
    params = fixed_target(params, target)
    end, traj = FLY(PID, PIDGains(), params, jax.random.PRNGKey(1), STEPS, normals=normals,
                    turbulence=turbulence)
    metrics = episode_metrics(jax.tree.map(lambda x: x[None], traj))
    return end.sim.wind.turbulence, jax.tree.map(lambda x: np.asarray(x[0]), metrics)


def assert_same_episode(raw, k, metrics):
    for name in ("sq_err", "fluct", "steps"):
        np.testing.assert_allclose(raw["episodes"][name][0, k], metrics[name], rtol=1e-6,
                                   atol=1e-12, err_msg=name)


@pytest.mark.slow  # validation: the paper's turbulence replayed
def test_turbulence_replay_carries_the_filters_and_matches_a_rollout():
    seeds = paper_seeds()
    levels = ("light", "off", "moderate")
    out = replay(PID, GAINS, "turbulence", "easy", jax.random.PRNGKey(0), levels=levels,
                 num_episodes=2, num_steps=STEPS)
    light, off, moderate = (out[level]["raw"] for level in levels)
    for m in out.values():
        assert m["rmse"] > 0 and m["n_seeds"] == 1 and m["n_out_of_bounds"] == 0
        assert m["n_reruns"] == 0 and {"fluct", "roll_rmse", "pitch_rmse"} <= set(m)

    # The first episode of a fresh process is an ordinary episode with JSBSim's normals.
    target = targets_rad("easy")[0]
    end, metrics = ordinary_episode("turbulence", "light", seeds[0], target,
                                    turbulence_normals(seeds[0], STEPS, skipped_frames=1))
    assert_same_episode(light, 0, metrics)
    np.testing.assert_allclose(light["turbulence_end"][0, 0], end, rtol=1e-6, atol=1e-9)
    assert np.all(light["turbulence_start"][0, 0] == 0)

    # Episode 2 starts where episode 1 ended; "off" freezes the state; moderate continues it.
    assert np.abs(light["turbulence_end"][0, 0]).max() > 0.1
    np.testing.assert_array_equal(light["turbulence_start"][0, 1], light["turbulence_end"][0, 0])
    np.testing.assert_array_equal(off["turbulence_start"][0], np.repeat(light["turbulence"], 2, 0))
    np.testing.assert_array_equal(off["turbulence_end"], off["turbulence_start"])
    assert off["position"] == light["position"]  # and nothing is drawn
    np.testing.assert_array_equal(moderate["turbulence_start"][0, 0], light["turbulence"][0])
    end, metrics = ordinary_episode("turbulence", "moderate", seeds[1], targets_rad("easy")[1],
                                    turbulence_normals(seeds[1], STEPS, skipped_frames=1),
                                    moderate["turbulence_start"][0, 1])
    assert_same_episode(moderate, 1, metrics)


def test_continuous_protocol_runs_one_stream_through_the_levels():
    out = replay(PID, GAINS, "turbulence", "easy", jax.random.PRNGKey(0),
                 levels=("light", "moderate"), protocol="continuous", num_episodes=2,
                 num_steps=STEPS, max_attempts=2)
    per_level = 3 * 4 + 2 * 4 * STEPS  # three resets (run_ic) and two episodes of frames
    positions = [int(out[level]["raw"]["position"][0]) for level in ("light", "moderate")]
    assert positions == [per_level, 2 * per_level]
    assert out["light"]["rmse"] != out["moderate"]["rmse"]


@pytest.mark.slow  # validation: the paper's gusts replayed
def test_gust_replay_flies_each_gust_in_its_drawn_direction():
    seeds = paper_seeds()
    out = replay(PID, GAINS, "gusts", "medium", jax.random.PRNGKey(0), levels=("severe",),
                 num_episodes=1, num_steps=STEPS, gust_steps=GUST_STEPS)
    _, metrics = ordinary_episode("gusts", "severe", seeds[0], targets_rad("medium")[0],
                                  gust_steps=GUST_STEPS)
    assert_same_episode(out["severe"]["raw"], 0, metrics)
    _, swapped = ordinary_episode("gusts", "severe", seeds[1], targets_rad("medium")[0],
                                  gust_steps=GUST_STEPS)
    assert not np.allclose(swapped["sq_err"], metrics["sq_err"], rtol=1e-3)


def test_out_of_bounds_episodes_are_flown_again_from_where_they_ended():
    out = replay(PID, GAINS, "turbulence", "easy", jax.random.PRNGKey(0),
                 levels=("light", "severe"), protocol="continuous", num_episodes=2,
                 num_steps=STEPS, max_attempts=2,
                 max_rate=1e-3)  # every attempt leaves its bounds on its first step
    m, raw = out["light"], out["light"]["raw"]
    assert m["n_reruns"] == 2 and m["n_out_of_bounds"] == 2
    np.testing.assert_array_equal(raw["attempts"], [[2, 2]])
    assert np.abs(raw["turbulence_start"][0, 0]).max() > 0  # the first attempt's end state
    per_level = 2 * 2 * (4 + 4) + 4  # two one-frame attempts per episode, and the last reset
    assert int(raw["position"][0]) == per_level
    assert int(out["severe"]["raw"]["position"][0]) == 2 * per_level
