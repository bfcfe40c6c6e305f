import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.paper_values import NO_WIND
from x8jax import PID, PIDGains, evaluate_policy, make_params
from x8jax.task.evaluate import (Trajectory, episode_metrics, rollout_targets, seed_statistics,
                            summarize_episodes)
from x8jax.task.targets import targets_rad

# Issue 2's acceptance: PID on the paper's no-wind targets, avg RMSE within these relative
# tolerances of the paper's (fluctuation within 25 %).
RMSE_TOLERANCE = {"easy": 0.10, "medium": 0.10, "hard": 0.15}


@pytest.mark.parametrize("refs", ["easy", "medium", "hard"])
def test_pid_reproduces_the_paper_without_wind(refs):
    gains = jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains())
    m = evaluate_policy(PID, gains, make_params("nominal"), refs)
    rmse, _, fluct = NO_WIND[("pid", "base")][refs]
    assert m["rmse"] == pytest.approx(rmse, rel=RMSE_TOLERANCE[refs])
    assert m["fluct"] == pytest.approx(fluct, rel=0.25)
    assert m["rmse"] == pytest.approx((m["roll_rmse"] + m["pitch_rmse"]) / 2)
    assert m["n_out_of_bounds"] == 0 and m["n_seeds"] == 1 and m["rmse_sem"] is None


def test_num_targets_flies_the_first_targets_of_the_set():
    """``num_targets=2``: the metrics of the set's first two targets, flown on their own."""
    gains = jax.tree.map(lambda x: jnp.asarray(x)[None], PIDGains())
    params = make_params("nominal")
    m = evaluate_policy(PID, gains, params, "easy", num_targets=2)
    expected = jax.jit(lambda: summarize_episodes(episode_metrics(rollout_targets(
        PID, PIDGains(), params, jnp.asarray(targets_rad("easy")[:2]), jax.random.PRNGKey(0),
        2000))))()
    assert m["rmse"] == pytest.approx(float(expected["rmse"]), rel=1e-5)
    assert m["rmse"] != pytest.approx(evaluate_policy(PID, gains, params, "easy")["rmse"],
                                      rel=1e-3)
    for bad in (0, 26):
        with pytest.raises(ValueError, match=f"num_targets={bad}: expected 1 to 25"):
            evaluate_policy(PID, gains, params, "easy", num_targets=bad)


def make_traj(errors, surfaces, out_of_bounds_at=None):
    n, t = errors.shape[:2]
    alive = np.ones((n, t), bool)
    oob = np.zeros((n, t), bool)
    if out_of_bounds_at is not None:
        episode, step = out_of_bounds_at
        oob[episode, step] = True
        alive[episode, step + 1:] = False
    return Trajectory(attitude=jnp.zeros((n, t, 2)), target=jnp.asarray(errors),
                      surfaces=jnp.asarray(surfaces), action=jnp.zeros((n, t, 2)),
                      alive=jnp.asarray(alive), out_of_bounds=jnp.asarray(oob))


def test_rmse_and_fluctuation_formulas():
    errors = np.zeros((2, 4, 2))
    errors[..., 0] = 0.3  # roll error everywhere
    errors[0, :, 1] = 0.4  # pitch error in episode 0 only
    surfaces = np.zeros((2, 4, 2))
    surfaces[0, :, 0] = [0.1, 0.2, 0.1, 0.1]  # |changes| 0.1, 0.1, 0.1, 0 -> mean 0.075
    m = summarize_episodes(episode_metrics(make_traj(errors, surfaces)))
    assert float(m["roll_rmse"]) == pytest.approx(0.3)
    assert float(m["pitch_rmse"]) == pytest.approx(np.sqrt(0.16 / 2))
    assert float(m["rmse"]) == pytest.approx((0.3 + np.sqrt(0.08)) / 2)
    assert float(m["fluct"]) == pytest.approx(0.075 / 4)  # mean over 2 episodes x 2 surfaces
    assert int(m["n_out_of_bounds"]) == 0


def test_out_of_bounds_episode_is_counted_and_its_later_steps_masked():
    errors = np.full((2, 4, 2), 0.1)
    errors[1, 2:, :] = 5.0  # the exit step and after: excluded
    m = summarize_episodes(episode_metrics(make_traj(errors, np.zeros((2, 4, 2)), (1, 2))))
    assert int(m["n_out_of_bounds"]) == 1
    assert float(m["rmse"]) == pytest.approx(0.1)


def test_seed_statistics_mean_and_sem():
    per_seed = {"rmse": np.array([0.1, 0.2, 0.3]), "fluct": np.array([1.0, 1.0, 1.0]),
                "roll_rmse": np.zeros(3), "pitch_rmse": np.zeros(3),
                "n_out_of_bounds": np.array([0, 1, 2])}
    s = seed_statistics(per_seed)
    assert s["rmse"] == pytest.approx(0.2)
    assert s["rmse_sem"] == pytest.approx(0.1 / np.sqrt(3))
    assert s["fluct_sem"] == 0.0 and s["n_out_of_bounds"] == 3 and s["n_seeds"] == 3
    assert s["rmse_per_seed"] == pytest.approx([0.1, 0.2, 0.3])


def test_error_split_separates_the_held_offset_from_the_response():
    """`benchmarks.steady_offset`: episodes with a constant held offset (+-0.02 rad in roll)
    and an alternating spread (0.01 in pitch) after a step response."""
    from benchmarks.steady_offset import RESPONSE_STEPS, error_split
    hold_from, steps = 500, 2000
    errors = np.zeros((2, steps, 2))
    errors[:, :RESPONSE_STEPS] = 0.3  # the response
    errors[0, hold_from:, 0], errors[1, hold_from:, 0] = 0.02, -0.02
    errors[:, hold_from:, 1] = 0.01 * (-1.0) ** np.arange(steps - hold_from)
    split = error_split(errors, hold_from)
    assert split["offset"] == pytest.approx([0.02, 0.0], abs=1e-12)
    assert split["spread"] == pytest.approx([0.0, 0.01])
    assert split["mean_square"][0] == pytest.approx([0.09, 0.09])
    assert split["mean_square"][1] == pytest.approx([0.0, 0.0])
    assert split["mean_square"][2] == pytest.approx([0.02**2, 0.01**2])
    response_ms = 0.09 * RESPONSE_STEPS / steps
    assert split["rmse"] == pytest.approx(np.sqrt([response_ms + 0.02**2 * 0.75,
                                                   response_ms + 0.01**2 * 0.75]))
    assert split["rmse_without_offset"] == pytest.approx(np.sqrt([response_ms,
                                                                  response_ms + 0.01**2 * 0.75]))


def test_side_split_separates_the_episodes_by_the_roll_targets_side():
    """`benchmarks.steady_offset.side_split`: right-side episodes off by 0.2 rad in roll in
    their response only, left-side ones by 0.1 rad in pitch throughout."""
    from benchmarks.steady_offset import RESPONSE_STEPS, side_split
    errors = np.zeros((4, 1000, 2))
    errors[:2, :RESPONSE_STEPS, 0] = 0.2
    errors[2:, :, 1] = 0.1
    sides = side_split(errors, np.array([True, True, False, False]))
    assert sides["right"]["response_rmse"] == pytest.approx([0.2, 0.0])
    assert sides["right"]["rmse"] == pytest.approx([0.2 * np.sqrt(RESPONSE_STEPS / 1000), 0.0])
    assert sides["left"]["rmse"] == pytest.approx([0.0, 0.1])
    assert sides["left"]["response_rmse"] == pytest.approx([0.0, 0.1])
