"""Training metrics for tools that read them: ``python -m experiments run ... --log
tensorboard DIR`` (or ``--log wandb DIR``).

The host loop that prints the progress lines (`x8jax.agents.host_loop.run_training`) hands each
line's metrics, one value per trained seed, to a `MetricLog`; nothing is logged from a
compiled program, so training runs the same programs at the same speed. Each seed is a run of
its own, ``DIR/CONTROLLER-VARIANT-TRAINING/seed_S``, with the scalars of its progress lines
(``episode_return``, ``eval_rmse``, ... and ``env_steps_per_s``) against the environment steps.

TensorBoard: event files written by tensorboardX (no TensorFlow; ``pip install
"x8jax[tensorboard]"``), read by ``tensorboard --logdir DIR``. wandb: offline runs under
``DIR/wandb`` (``pip install "x8jax[wandb]"``), uploaded later with ``wandb sync`` if wanted,
as the paper's code logged to wandb.
"""

from __future__ import annotations

import os

import numpy as np

LOGGERS = {"tensorboard": ("tensorboardX", "tensorboard"), "wandb": ("wandb", "wandb")}


def check_log(kind: str) -> None:
    """A clear error for an unknown ``--log`` kind or one whose library is missing."""
    if kind not in LOGGERS:
        raise ValueError(f"--log {kind!r}: choose one of {', '.join(LOGGERS)}")
    module, extra = LOGGERS[kind]
    try:
        __import__(module)
    except ImportError as error:
        raise ValueError(f"--log {kind} needs {module}: pip install \"x8jax[{extra}]\"") \
            from error


class MetricLog:
    """``for_run(name, seeds)`` gives the callable `run_training` calls with
    ``(env_steps, {metric: per-seed values})``; `close` flushes every run."""

    def __init__(self, kind: str, directory: str):
        check_log(kind)
        self.kind, self.directory = kind, directory
        self.writers = {}

    def _writer(self, run: str, seed: int):
        key = (run, seed)
        if key not in self.writers:
            path = os.path.join(self.directory, run, f"seed_{seed}")
            if self.kind == "tensorboard":
                from tensorboardX import SummaryWriter
                self.writers[key] = SummaryWriter(logdir=path)
            else:
                import wandb
                os.makedirs(path, exist_ok=True)
                self.writers[key] = wandb.init(mode="offline", dir=path, project="x8jax",
                                               group=run, name=f"{run}/seed_{seed}",
                                               reinit="create_new")
        return self.writers[key]

    def for_run(self, run: str, seeds):
        """The progress callback of one trained run, its seeds in order."""
        def log(env_steps: int, scalars: dict) -> None:
            for i, seed in enumerate(seeds):
                writer = self._writer(run, seed)
                values = {name: float(np.asarray(v)[i]) for name, v in scalars.items()
                          if np.isfinite(np.asarray(v)[i])}
                if self.kind == "tensorboard":
                    for name, value in values.items():
                        writer.add_scalar(name, value, env_steps)
                else:
                    writer.log(values, step=env_steps)
        return log

    def close(self) -> None:
        for writer in self.writers.values():
            (writer.close if self.kind == "tensorboard" else writer.finish)()
        self.writers.clear()
