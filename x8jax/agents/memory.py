"""Memory for policies (ours, beyond the paper): stacked observation history and a GRU.

The paper's conclusion asks for policies that remember past observations, since gusts make the
task partially observable. Two kinds, both carried through an episode and reset at its start:

* ``history``: the last ``length`` observations stacked, oldest first (the paper's environment's
  ``obs_hist_size``). At an episode start the buffer is filled with the first observation.
* ``gru``: a dense tanh embedding of the observation feeding a GRU cell (PyTorch's equations);
  the network heads read its hidden state. Training re-runs the cell over stored sequences.

Pure functions over parameter dicts, like `x8jax.agents.networks`, and batched by broadcasting
over leading axes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from x8jax.agents.networks import init_dense, orthogonal_kernel

MEMORIES = ("none", "history", "gru")


def push_history(buffer, obs, start):
    """The buffer (..., length, n) with ``obs`` (..., n) appended and the oldest dropped; where
    ``start`` (...) is True (an episode's first observation) every slot holds ``obs``."""
    shifted = jnp.concatenate([buffer[..., 1:, :], obs[..., None, :]], axis=-2)
    filled = jnp.broadcast_to(obs[..., None, :], buffer.shape)
    return jnp.where(jnp.asarray(start)[..., None, None], filled, shifted)


def flat_history(buffer):
    """The network input of a history buffer: (..., length * n)."""
    return buffer.reshape(buffer.shape[:-2] + (-1,))


def init_gru(key, inputs: int, embed: int, hidden: int, dtype=None) -> dict:
    """An embedding layer (orthogonal, gain sqrt 2, as PPO's MLP layers) and a GRU cell with
    orthogonal input and recurrent kernels per gate (reset, update, candidate) and zero biases."""
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    k_embed, k_input, k_hidden = jax.random.split(key, 3)
    kernels = lambda k, fan_in: jnp.concatenate(
        [orthogonal_kernel(g, fan_in, hidden, 1.0, dtype) for g in jax.random.split(k, 3)],
        axis=1)
    return {"embed": init_dense(k_embed, inputs, embed, "orthogonal", 2.0 ** 0.5, dtype),
            "input_kernel": kernels(k_input, embed), "input_bias": jnp.zeros((3 * hidden,), dtype),
            "hidden_kernel": kernels(k_hidden, hidden),
            "hidden_bias": jnp.zeros((3 * hidden,), dtype)}


def gru_step(params: dict, hidden, obs):
    """The GRU's next hidden state (..., hidden) after observation ``obs`` (..., inputs)."""
    x = jnp.tanh(obs @ params["embed"]["kernel"] + params["embed"]["bias"])
    gx = x @ params["input_kernel"] + params["input_bias"]
    gh = hidden @ params["hidden_kernel"] + params["hidden_bias"]
    size = hidden.shape[-1]
    reset = jax.nn.sigmoid(gx[..., :size] + gh[..., :size])
    update = jax.nn.sigmoid(gx[..., size:2 * size] + gh[..., size:2 * size])
    candidate = jnp.tanh(gx[..., 2 * size:] + reset * gh[..., 2 * size:])
    return (1.0 - update) * candidate + update * hidden


def gru_sequence(params: dict, hidden, obs, start):
    """The hidden states along a sequence: obs (L, ..., inputs), start (L, ...) True where an
    episode begins (the state is zeroed before that step), from ``hidden`` (..., size)."""
    def one(h, xs):
        o, s = xs
        h = gru_step(params, jnp.where(s[..., None], 0.0, h), o)
        return h, h

    return jax.lax.scan(one, hidden, (obs, start))[1]
