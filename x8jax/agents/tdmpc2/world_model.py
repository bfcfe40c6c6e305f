"""TD-MPC2's world model as pure functions over a dict of weights.

Parts (Hansen et al., ICLR 2024): an encoder and latent dynamics that end in SimNorm, a reward
head and an ensemble of Q heads that predict two-hot distributions over symlog bins, and a
squashed-Gaussian policy prior. Hidden layers are Linear -> LayerNorm -> Mish; the Q heads apply
dropout after their first Linear; reward and Q output layers start at zero, other weights are a
truncated normal of std 0.02 with zero biases.

``params = {"encoder", "dynamics", "reward", "policy", "q"}``; ``q`` holds the heads stacked on a
leading axis. `model_functions(config)` binds these to the interface the planner uses.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from x8jax.agents.tdmpc2.config import TDMPC2Config
from x8jax.task.obs_transforms import scale_obs

MODEL_PARTS = ("encoder", "dynamics", "reward", "q")  # trained by the world-model loss
LAYER_NORM_EPS = 1e-5
INIT_STD = 0.02


# ---------------------------------------------------------------- discrete regression

def symlog(x):
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x):
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


def bin_centres(config: TDMPC2Config, dtype=None):
    return jnp.linspace(config.vmin, config.vmax, config.num_bins, dtype=dtype)


def two_hot(config: TDMPC2Config, x):
    """(..., num_bins) weights on the two bins around symlog(x), clipped to the support."""
    bin_size = (config.vmax - config.vmin) / (config.num_bins - 1)
    position = (jnp.clip(symlog(x), config.vmin, config.vmax) - config.vmin) / bin_size
    lower = jnp.clip(jnp.floor(position), 0, config.num_bins - 2)
    upper_weight = position - lower
    index = jnp.arange(config.num_bins, dtype=lower.dtype)
    return (jnp.where(index == lower[..., None], 1.0 - upper_weight[..., None], 0.0)
            + jnp.where(index == lower[..., None] + 1, upper_weight[..., None], 0.0))


def two_hot_inv(config: TDMPC2Config, logits):
    """The value a (..., num_bins) logit vector predicts: symexp of the expected bin."""
    probs = jax.nn.softmax(logits, axis=-1)
    return symexp(jnp.sum(probs * bin_centres(config, logits.dtype), axis=-1))


def soft_cross_entropy(config: TDMPC2Config, logits, target):
    """Cross-entropy of logits (..., num_bins) against the two-hot encoding of target (...)."""
    return -jnp.sum(two_hot(config, target) * jax.nn.log_softmax(logits, axis=-1), axis=-1)


# ---------------------------------------------------------------- layers

def simnorm(x, group_size: int):
    """Softmax within consecutive groups of ``group_size`` latent entries."""
    groups = x.reshape(x.shape[:-1] + (-1, group_size))
    return jax.nn.softmax(groups, axis=-1).reshape(x.shape)


MISH_LINEAR_ABOVE = 20.0  # tanh(softplus(x)) rounds to 1 beyond this in float32 and float64


def mish(x):
    """x tanh(softplus(x)) with one exp: tanh(log(1 + e)) = n / (n + 2), n = e (e + 2), e = exp(x).

    `jax.nn.mish` spends three transcendentals (exp, log1p, tanh) per element; at these layer
    widths the elementwise work rivals the matrix products on a CPU (docs/tdmpc2.md). Clamping
    the exponent keeps n finite; beyond it the factor is 1 to working precision.
    """
    e = jnp.exp(jnp.minimum(x, MISH_LINEAR_ABOVE))
    n = e * (e + 2.0)
    return x * (n / (n + 2.0))


def layer_norm(x, scale, bias):
    mean = x.mean(axis=-1, keepdims=True)
    var = jnp.square(x - mean).mean(axis=-1, keepdims=True)
    return (x - mean) * jax.lax.rsqrt(var + LAYER_NORM_EPS) * scale + bias


def init_linear(key, n_in: int, n_out: int, dtype, zero: bool = False, normed: bool = False):
    weight = (jnp.zeros((n_in, n_out), dtype) if zero else
              INIT_STD * jax.random.truncated_normal(key, -2.0, 2.0, (n_in, n_out), dtype))
    layer = {"w": weight, "b": jnp.zeros((n_out,), dtype)}
    if normed:
        layer.update(ln_scale=jnp.ones((n_out,), dtype), ln_bias=jnp.zeros((n_out,), dtype))
    return layer


def init_mlp(key, n_in: int, hidden: tuple, n_out: int, dtype, normed_out: bool = False,
             zero_out: bool = False):
    """Hidden NormedLinear layers, then a Linear (or NormedLinear, for a SimNorm output)."""
    keys = jax.random.split(key, len(hidden) + 1)
    sizes = (n_in,) + tuple(hidden)
    layers = tuple(init_linear(k, a, b, dtype, normed=True)
                   for k, a, b in zip(keys[:-1], sizes[:-1], sizes[1:]))
    out = init_linear(keys[-1], sizes[-1], n_out, dtype, zero=zero_out, normed=normed_out)
    return {"hidden": layers, "out": out}


def apply_mlp(params, x, out_activation: Callable | None = None, dropout_rate: float = 0.0,
              dropout_key=None):
    """The MLP on x (..., n_in); dropout after the first Linear when a key is given."""
    for i, layer in enumerate(params["hidden"]):
        x = x @ layer["w"] + layer["b"]
        if i == 0 and dropout_key is not None and dropout_rate > 0:
            keep = jax.random.bernoulli(dropout_key, 1.0 - dropout_rate, x.shape)
            x = jnp.where(keep, x / (1.0 - dropout_rate), 0.0)
        x = mish(layer_norm(x, layer["ln_scale"], layer["ln_bias"]))
    out = params["out"]
    x = x @ out["w"] + out["b"]
    if "ln_scale" in out:
        x = layer_norm(x, out["ln_scale"], out["ln_bias"])
    return x if out_activation is None else out_activation(x)


# ---------------------------------------------------------------- the model

def init_params(config: TDMPC2Config, key, obs_dim: int, action_dim: int, dtype=None) -> dict:
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    k_enc, k_dyn, k_rew, k_pi, k_q = jax.random.split(key, 5)
    latent, hidden = config.latent_dim, (config.mlp_dim, config.mlp_dim)
    za = latent + action_dim
    q_keys = jax.random.split(k_q, config.num_q)
    return {
        "encoder": init_mlp(k_enc, obs_dim, (config.enc_dim,), latent, dtype, normed_out=True),
        "dynamics": init_mlp(k_dyn, za, hidden, latent, dtype, normed_out=True),
        "reward": init_mlp(k_rew, za, hidden, config.num_bins, dtype, zero_out=True),
        "policy": init_mlp(k_pi, latent, hidden, 2 * action_dim, dtype),
        "q": jax.vmap(lambda k: init_mlp(k, za, hidden, config.num_bins, dtype,
                                         zero_out=True))(q_keys),
    }


def encode(config: TDMPC2Config, params, obs):
    if config.obs_scaling:
        obs = scale_obs(obs)
    return apply_mlp(params["encoder"], obs, lambda x: simnorm(x, config.simnorm_dim))


def next_latent(config: TDMPC2Config, params, z, action):
    return apply_mlp(params["dynamics"], jnp.concatenate([z, action], axis=-1),
                     lambda x: simnorm(x, config.simnorm_dim))


def reward_logits(params, z, action):
    return apply_mlp(params["reward"], jnp.concatenate([z, action], axis=-1))


class PriorSample(NamedTuple):
    action: jnp.ndarray  # tanh of a reparameterised Gaussian sample
    mean_action: jnp.ndarray  # tanh of the mean: the deterministic action
    mean: jnp.ndarray  # the Gaussian's mean before tanh
    log_prob: jnp.ndarray  # of the squashed sample, tanh correction included
    scaled_log_prob: jnp.ndarray  # the policy loss's entropy term (see `policy_prior`)


def policy_prior(config: TDMPC2Config, policy_params, z, key) -> PriorSample:
    """Squashed Gaussian; log_std = min + (max - min) (tanh(x) + 1) / 2.

    ``scaled_log_prob`` is the log-probability as TD-MPC2's code, in the version the paper ran,
    feeds its entropy term: the Gaussian part, with 0.5 log(2 pi) taken once, multiplied by the
    action dimension, then the tanh correction. It weights the entropy about A = 2 times as
    much as ``log_prob`` does (the constant does not change gradients)."""
    mean, raw_log_std = jnp.split(apply_mlp(policy_params, z), 2, axis=-1)
    log_std = config.log_std_min + 0.5 * (config.log_std_max - config.log_std_min) * (
        jnp.tanh(raw_log_std) + 1.0)
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    u = mean + eps * jnp.exp(log_std)
    residual = jnp.sum(-0.5 * jnp.square(eps) - log_std, axis=-1)
    half_log_2pi = 0.5 * jnp.log(2 * jnp.pi)
    action_dim = mean.shape[-1]
    # log(1 - tanh(u)^2), written to stay finite where tanh saturates.
    log_det = jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), axis=-1)
    return PriorSample(jnp.tanh(u), jnp.tanh(mean), mean,
                       residual - action_dim * half_log_2pi - log_det,
                       action_dim * (residual - half_log_2pi) - log_det)


def prior_mean_action(policy_params, z):
    """The policy prior's deterministic action tanh(mean), without drawing a sample."""
    return jnp.tanh(jnp.split(apply_mlp(policy_params, z), 2, axis=-1)[0])


def q_logits_all(q_params, z, action, dropout_rate: float = 0.0, dropout_key=None):
    """(num_q, ..., num_bins) logits of every head; dropout (training) when a key is given."""
    za = jnp.concatenate([z, action], axis=-1)
    num_q = jax.tree.leaves(q_params)[0].shape[0]
    if dropout_key is None:
        return jax.vmap(lambda p: apply_mlp(p, za))(q_params)
    keys = jax.random.split(dropout_key, num_q)
    return jax.vmap(lambda p, k: apply_mlp(p, za, None, dropout_rate, k))(q_params, keys)


def two_random_heads(q_params, key):
    """Two distinct heads of the ensemble, drawn uniformly, stacked on the leading axis.

    With two heads that is both of them, in an order no caller depends on (they take the min or
    the mean), so they are returned as they are: no gather, hence under a vmap over keys (the
    planner batched over episodes) no per-episode copies of the weights.
    """
    num_q = jax.tree.leaves(q_params)[0].shape[0]
    if num_q == 2:
        return q_params
    chosen = jax.random.choice(key, num_q, (2,), replace=False)
    return jax.tree.map(lambda p: p[chosen], q_params)


def q_pair(config: TDMPC2Config, q_params, z, action, key, dropout_key=None):
    """(2, ...) values of two random heads (their min gives TD targets, their mean the rest)."""
    logits = q_logits_all(two_random_heads(q_params, key), z, action, config.q_dropout,
                          dropout_key)
    return two_hot_inv(config, logits)


class ModelFunctions(NamedTuple):
    """What the planner needs from a model; tests substitute a hand-made one."""

    encode: Callable  # (params, obs) -> z
    next: Callable  # (params, z, a) -> z'
    reward: Callable  # (params, z, a) -> r
    prior_action: Callable  # (params, z, key) -> a sampled from the policy prior
    prior_mean_action: Callable  # (params, z) -> the prior's deterministic action, tanh(mean)
    value: Callable  # (params, z, a, key) -> mean of two random Q heads


def model_functions(config: TDMPC2Config) -> ModelFunctions:
    return ModelFunctions(
        encode=lambda p, obs: encode(config, p, obs),
        next=lambda p, z, a: next_latent(config, p, z, a),
        reward=lambda p, z, a: two_hot_inv(config, reward_logits(p, z, a)),
        prior_action=lambda p, z, key: policy_prior(config, p["policy"], z, key).action,
        prior_mean_action=lambda p, z: prior_mean_action(p["policy"], z),
        value=lambda p, z, a, key: q_pair(config, p["q"], z, a, key).mean(axis=0),
    )
