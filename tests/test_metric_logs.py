"""``--log tensorboard DIR``: the host loop's progress metrics, per seed, in event files that
TensorBoard reads (read back here with tensorboardX's own protobuf, no TensorFlow)."""

import struct

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("tensorboardX")

from experiments.__main__ import main  # noqa: E402
from experiments.metric_logs import MetricLog  # noqa: E402
from test_registry import toy  # noqa: E402,F401  (the registry's toy algorithm)
from x8jax import make_params  # noqa: E402
from x8jax.agents.host_loop import run_training  # noqa: E402


def scalars(run_dir) -> dict:
    """``{tag: [(step, value), ...]}`` of the event files in ``run_dir`` (TFRecord framing:
    length, its CRC, the Event protobuf, its CRC)."""
    from tensorboardX.proto import event_pb2
    found = {}
    for path in sorted(run_dir.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        at = 0
        while at < len(data):
            length = struct.unpack_from("<Q", data, at)[0]
            event = event_pb2.Event.FromString(data[at + 12:at + 12 + length])
            at += 12 + length + 4
            for value in event.summary.value:
                found.setdefault(value.tag, []).append((event.step, value.simple_value))
    return found


def test_the_host_loop_logs_each_seeds_progress_metrics(toy, tmp_path):  # noqa: F811
    trainer = toy.make_trainer(toy.config("tiny"), make_params("nominal"))
    keys = jnp.stack([jax.random.PRNGKey(1), jax.random.PRNGKey(2)])
    log = MetricLog("tensorboard", str(tmp_path))
    result, _ = run_training(trainer, keys, progress=None, print_every_s=0.0, chunk=1,
                             log_metrics=log.for_run("toy-base-nominal", (1, 2)))
    log.close()
    returns = np.asarray(result["metrics"]["episode_return"])  # (seeds, iterations)
    for i, seed in enumerate((1, 2)):
        found = scalars(tmp_path / "toy-base-nominal" / f"seed_{seed}")
        assert [step for step, _ in found["episode_return"]] == [50, 100, 150, 200]
        np.testing.assert_allclose([v for _, v in found["episode_return"]], returns[i],
                                   rtol=1e-6)
        assert len(found["mean_error"]) == 4
        assert len(found["env_steps_per_s"]) == 3  # every line after the first, compiling one
    assert returns[0, -1] != returns[1, -1]  # the seeds' own values, not one copied


def test_an_unknown_log_kind_is_refused_before_any_work(capsys):
    assert main(["run", "nominal", "--algos", "pid", "--log", "mlflow", "/tmp/x8jax-x"]) == 2
    assert "--log 'mlflow': choose one of tensorboard, wandb" in capsys.readouterr().err


@pytest.mark.slow  # a whole sweep with its evaluations
def test_the_sweep_cli_logs_its_trainings(toy, tmp_path):  # noqa: F811
    logs = tmp_path / "tb"
    assert main(["run", "nominal", "--algos", "toy", "--preset", "tiny", "--seeds", "2",
                 "--out", str(tmp_path / "out"), "--log", "tensorboard", str(logs)]) == 0
    runs = sorted(p.name for p in (logs / "toy-base-nominal").iterdir())
    assert runs == ["seed_1", "seed_2164"]  # the sweeps' seeds
    for run in runs:
        found = scalars(logs / "toy-base-nominal" / run)
        assert found["episode_return"][-1][0] == 200 and "mean_error" in found
