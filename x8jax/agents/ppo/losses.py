"""PPO's loss and what it trains on: GAE, the rollout cut into a flat batch (MLP) or into
sequences (GRU), the forward pass over each, and the clipped surrogate with CAPS."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from x8jax.agents.memory import gru_sequence
from x8jax.agents.networks import mlp, normal_entropy, normal_log_prob
from x8jax.agents.ppo.config import PPOHyper
from x8jax.agents.ppo.networks import actor_distribution, value


def advantages_and_returns(traj: dict, last_value, hyper: PPOHyper,
                           truncation_bootstrap: str = "final_obs"):
    """GAE over a (T, N) rollout. ``"final_obs"``: where an episode ended, the next value is that
    of its final observation (a truncation bootstraps), zeroed only on termination, and the trace
    stops there. ``"next_episode"`` (the paper's code): the next value is always the next step's
    (after an end, the fresh episode's first observation), and only termination zeroes it and
    stops the trace."""
    following = jnp.concatenate([traj["value"][1:], last_value[None]])
    if truncation_bootstrap == "next_episode":
        next_value, stops = following, traj["terminated"]
    else:
        next_value, stops = jnp.where(traj["done"], traj["final_value"], following), traj["done"]
    not_terminal = 1.0 - traj["terminated"].astype(next_value.dtype)
    delta = traj["reward"] + hyper.gamma * next_value * not_terminal - traj["value"]
    carry_on = 1.0 - stops.astype(delta.dtype)

    def backward(following, x):
        delta_t, carry_t = x
        adv = delta_t + hyper.gamma * hyper.gae_lambda * carry_t * following
        return adv, adv

    _, adv = jax.lax.scan(backward, jnp.zeros_like(last_value), (delta, carry_on), reverse=True)
    return adv, adv + traj["value"]


def with_final_value(params, traj: dict, truncation_bootstrap: str) -> dict:
    """The rollout with its final observations' values, where the GAE bootstraps from them."""
    if truncation_bootstrap == "next_episode":
        return traj
    return {**traj, "final_value": value(params, traj["final_obs"])}


def training_batch(params, traj: dict, last_obs, hyper: PPOHyper,
                   truncation_bootstrap: str = "final_obs") -> dict:
    """A (T, N) rollout as one flat batch: advantages, returns, and CAPS's next observations
    (the observation itself where the episode ended)."""
    traj = with_final_value(params, traj, truncation_bootstrap)
    advantage, returns = advantages_and_returns(traj, value(params, last_obs), hyper,
                                                truncation_bootstrap)
    following_obs = jnp.concatenate([traj["obs"][1:], last_obs[None]])
    batch = {"obs": traj["obs"], "action": traj["action"], "log_prob": traj["log_prob"],
             "value": traj["value"], "advantage": advantage, "return": returns,
             "caps_next_obs": jnp.where(traj["done"][..., None], traj["obs"], following_obs)}
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)


def sequence_batch(params, traj: dict, last_critic_in, hyper: PPOHyper, length: int,
                   truncation_bootstrap: str = "final_obs") -> dict:
    """A (T, N) GRU rollout as (N * T / length) sequences of ``length`` steps, each with the
    hidden states entering its first step; advantages and returns as `training_batch`'s."""
    traj = with_final_value(params, traj, truncation_bootstrap)
    advantage, returns = advantages_and_returns(traj, value(params, last_critic_in), hyper,
                                                truncation_bootstrap)
    steps = {"obs": traj["obs"], "start": traj["start"], "action": traj["action"],
             "log_prob": traj["log_prob"], "value": traj["value"], "advantage": advantage,
             "return": returns}

    def sequences(x):  # (T, N, ...) -> (T / length * N, length, ...), sequence c * N + n
        x = x.reshape((x.shape[0] // length, length) + x.shape[1:])
        return jnp.moveaxis(x, 2, 1).reshape((-1, length) + x.shape[3:])

    first = lambda h: h[::length].reshape((-1,) + h.shape[2:])
    return {**jax.tree.map(sequences, steps), "memory_in": jax.tree.map(first, traj["memory_in"])}


def feedforward(params, batch):
    """The MLPs on a flat batch: (mean, log-std, value, CAPS term against the next inputs)."""
    mean, log_std = actor_distribution(params, batch["obs"])
    caps = jnp.mean((mean - mlp(params["actor"], batch["caps_next_obs"], "tanh")) ** 2)
    return mean, log_std, value(params, batch["obs"]), caps


def recurrent(params, batch):
    """The GRU networks re-run over a batch of sequences (`sequence_batch`, leading axes
    (sequences, steps)); CAPS compares each step's mean with the next one's in its sequence,
    counting zero where the next step starts an episode or the sequence ends."""
    obs, start = (jnp.swapaxes(batch[k], 0, 1) for k in ("obs", "start"))  # time major
    both = jax.tree.map(lambda a, c: jnp.stack([a, c]), params["actor_memory"],
                        params["critic_memory"])
    # One scan for both networks (a leading axis of 2): half the sequential steps.
    actor_in, critic_in = jax.vmap(gru_sequence, in_axes=(0, 0, None, None))(
        both, jnp.stack(batch["memory_in"]), obs, start)
    mean, log_std = actor_distribution(params, jnp.swapaxes(actor_in, 0, 1))
    same_episode = ~batch["start"][:, 1:, None]
    change = jnp.where(same_episode, (mean[:, :-1] - mean[:, 1:]) ** 2, 0.0)
    caps = change.sum() / mean.size
    return mean, log_std, value(params, jnp.swapaxes(critic_in, 0, 1)), caps


def ppo_loss(params, batch, hyper: PPOHyper, forward=feedforward):
    """Clipped surrogate + clipped value loss - entropy bonus + CAPS temporal term; ``forward``
    is the memory kind's pass over the batch (`feedforward` or `recurrent`)."""
    mean, log_std, new_value, caps = forward(params, batch)
    log_ratio = normal_log_prob(batch["action"], mean, log_std) - batch["log_prob"]
    ratio = jnp.exp(log_ratio)
    adv = batch["advantage"]
    adv = (adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)
    clip = hyper.clip_coef
    pg_loss = jnp.maximum(-adv * ratio, -adv * jnp.clip(ratio, 1 - clip, 1 + clip)).mean()
    clipped_value = batch["value"] + jnp.clip(new_value - batch["value"], -clip, clip)
    v_loss = 0.5 * jnp.maximum((new_value - batch["return"]) ** 2,
                               (clipped_value - batch["return"]) ** 2).mean()
    entropy = normal_entropy(log_std).mean()
    total = pg_loss - hyper.ent_coef * entropy + hyper.vf_coef * v_loss + hyper.caps_lambda * caps
    info = {"pg_loss": pg_loss, "v_loss": v_loss, "entropy": entropy, "caps_loss": caps,
            "approx_kl": ((ratio - 1) - log_ratio).mean(),
            "clip_fraction": (jnp.abs(ratio - 1) > clip).mean()}
    return total, info
