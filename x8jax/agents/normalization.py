"""Reward normalisation with gymnasium's ``NormalizeReward`` semantics (what CleanRL wraps around
the paper's environments), as a pure state carried through training.

Per environment (CleanRL wraps each environment separately) a discounted return
``G <- gamma G (1 - reset) + r`` is kept, and a running mean and variance of that environment's G
values (``RunningMeanStd``: mean 0, var 1, count 1e-4 at the start, one value per step) gives its
scale: the learner sees ``r / sqrt(var + 1e-8)`` (no centring). As in gymnasium, ``reset`` is
the flag of the step that produced ``r``, and gymnasium passes *terminated* only: in this task,
which never terminates, the return then runs on across episode boundaries. The configs'
``return_reset_on_truncation=True`` also restarts it when an episode is truncated. Training
only: evaluation sees no normalisation.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RunningMeanStd:
    mean: jnp.ndarray
    var: jnp.ndarray
    count: jnp.ndarray

    @classmethod
    def create(cls, shape=(), dtype=None):
        dtype = jnp.zeros(()).dtype if dtype is None else dtype
        return cls(mean=jnp.zeros(shape, dtype), var=jnp.ones(shape, dtype),
                   count=jnp.full(shape, 1e-4, dtype))

    def update(self, batch_mean, batch_var, batch_count) -> "RunningMeanStd":
        """Merge a batch's moments into the running ones (Chan et al.), elementwise."""
        delta = batch_mean - self.mean
        total = self.count + batch_count
        m2 = (self.var * self.count + batch_var * batch_count
              + delta**2 * self.count * batch_count / total)
        return RunningMeanStd(mean=self.mean + delta * batch_count / total, var=m2 / total,
                              count=total)


@struct.dataclass
class RewardNormalizer:
    returns: jnp.ndarray  # (num_envs,) discounted return so far
    rms: RunningMeanStd

    @classmethod
    def create(cls, num_envs: int, dtype=None):
        dtype = jnp.zeros(()).dtype if dtype is None else dtype
        return cls(returns=jnp.zeros((num_envs,), dtype),
                   rms=RunningMeanStd.create((num_envs,), dtype))

    @property
    def scale(self):
        """The divisor, averaged over the environments (for learning curves)."""
        return jnp.mean(jnp.sqrt(self.rms.var + 1e-8))

    def normalize(self, reward, reset, gamma) -> tuple:
        """(new normaliser, reward / sqrt(var + 1e-8)) for one step of all environments."""
        returns = self.returns * gamma * (1.0 - reset.astype(reward.dtype)) + reward
        rms = self.rms.update(returns, jnp.zeros_like(returns), jnp.ones_like(returns))
        return RewardNormalizer(returns=returns, rms=rms), reward / jnp.sqrt(rms.var + 1e-8)

    def step(self, reward, terminated, truncated, gamma, enabled: bool,
             reset_on_truncation: bool) -> tuple:
        """(new normaliser, the reward the learner sees) as the configs ask: `normalize` with
        the return restarting on termination (gymnasium), or on any episode end with
        ``reset_on_truncation``; the raw reward unless ``enabled`` (static switches)."""
        if not enabled:
            return self, reward
        return self.normalize(reward, (terminated | truncated) if reset_on_truncation
                              else terminated, gamma)
