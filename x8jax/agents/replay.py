"""A fixed-capacity ring replay buffer over any pytree of transitions, pure and vmappable.

Two ways to sample: `ReplayBuffer.sample` draws single transitions (SAC), and
`ReplayBuffer.sample_sequences` draws windows of consecutive transitions with a mask that ends at
the first episode end (TD-MPC2; the transitions then hold a boolean ``done``).

Within a block of training steps new transitions go to a small `Pending` block, and the big
buffer is only read; `ReplayBuffer.flush` writes the block at the end. Sampling sees the pending
transitions as if they had been added already (the ``size`` most recent transitions of the
stream, oldest overwritten first), so the result is that of a plain ring buffer. The split is
for speed: XLA:CPU runs independent operations concurrently, so a buffer that is both gathered
from and updated in place within one loop step gets copied whole on every step (measured:
~30-50 ms per step at 1e6 transitions).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


def _zeros_like_leading(example, length: int):
    return jax.tree.map(lambda x: jnp.zeros((length,) + jnp.shape(x), jnp.asarray(x).dtype),
                        example)


def _write(store, batch, start):
    """``store`` with ``batch`` written at slots start, start + 1, ... (mod its length)."""
    n = jax.tree.leaves(batch)[0].shape[0]
    length = jax.tree.leaves(store)[0].shape[0]
    slots = (start + jnp.arange(n)) % length
    return jax.tree.map(lambda s, x: s.at[slots].set(x.astype(s.dtype)), store, batch)


@struct.dataclass
class Pending:
    """Transitions added during the current block, not yet written to the buffer."""

    data: dict  # every leaf (block_size, ...)
    count: jnp.ndarray

    def add(self, batch: dict) -> "Pending":
        n = jax.tree.leaves(batch)[0].shape[0]
        return Pending(data=_write(self.data, batch, self.count), count=self.count + n)


@struct.dataclass
class ReplayBuffer:
    """The ``size`` most recent transitions of a stream, in a ring of ``capacity`` slots."""

    data: dict  # pytree, every leaf (capacity, ...)
    pointer: jnp.ndarray  # next slot to write
    size: jnp.ndarray  # slots filled

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]

    @classmethod
    def create(cls, example: dict, capacity: int) -> "ReplayBuffer":
        """An empty buffer for transitions shaped like ``example`` (one transition, no batch)."""
        if capacity < 1:
            raise ValueError(f"replay capacity must be at least 1, got {capacity}")
        return cls(data=_zeros_like_leading(example, capacity),
                   pointer=jnp.asarray(0, jnp.int32), size=jnp.asarray(0, jnp.int32))

    def add(self, batch: dict) -> "ReplayBuffer":
        """Write a batch of transitions (leading axis n), overwriting the oldest when full."""
        n = jax.tree.leaves(batch)[0].shape[0]
        return ReplayBuffer(data=_write(self.data, batch, self.pointer),
                            pointer=(self.pointer + n) % self.capacity,
                            size=jnp.minimum(self.size + n, self.capacity))

    def pending(self, block_size: int) -> Pending:
        """An empty block for up to ``block_size`` transitions."""
        example = jax.tree.map(lambda x: x[0], self.data)
        return Pending(data=_zeros_like_leading(example, block_size),
                       count=jnp.asarray(0, jnp.int32))

    def flush(self, pending: Pending) -> "ReplayBuffer":
        """The buffer with a full pending block added."""
        return self.add(pending.data)

    def sample(self, key, batch_size: int, pending: Pending | None = None) -> dict:
        """``batch_size`` transitions drawn uniformly (with replacement) from those held,
        counting ``pending`` ones as added."""
        n_pending = jnp.asarray(0, jnp.int32) if pending is None else pending.count
        held = jnp.minimum(self.size + n_pending, self.capacity)
        age = jax.random.randint(key, (batch_size,), 0, jnp.maximum(held, 1))  # 0 = newest
        slot = (self.pointer - 1 - (age - n_pending)) % self.capacity
        stored = jax.tree.map(lambda store: store[slot], self.data)
        if pending is None:
            return stored
        recent = age < n_pending
        pending_slot = jnp.clip(n_pending - 1 - age, 0, None)
        fresh = jax.tree.map(lambda store: store[pending_slot], pending.data)
        return jax.tree.map(
            lambda f, s: jnp.where(recent.reshape(recent.shape + (1,) * (f.ndim - 1)), f, s),
            fresh, stored)

    def sample_sequences(self, key, batch_size: int, horizon: int):
        """``batch_size`` windows of ``horizon`` consecutive transitions, each start drawn
        uniformly among the windows inside those held (pending ones are not seen).

        Returns ``(window, mask)``: ``window`` the data with every leaf (horizon, batch_size,
        ...), oldest step first; ``mask`` (horizon, batch_size) bool, True while no earlier step
        of the window ended an episode (the data's ``done`` leaf), so the steps after an episode
        end can be left out.
        """
        if not isinstance(self.data, dict) or "done" not in self.data:
            raise ValueError("sample_sequences needs transitions with a boolean 'done' entry; "
                             f"these hold {jax.tree.structure(self.data)}")
        oldest = (self.pointer - self.size) % self.capacity
        start = jax.random.randint(key, (batch_size,), 0,
                                   jnp.maximum(self.size - horizon + 1, 1))
        slot = (oldest + start[None, :] + jnp.arange(horizon)[:, None]) % self.capacity
        window = jax.tree.map(lambda store: store[slot], self.data)
        ended_before = jnp.concatenate([jnp.zeros_like(window["done"][:1]),
                                        window["done"][:-1]])
        return window, jnp.cumsum(ended_before, axis=0) == 0
