"""SAC's three losses on a replay batch, pure functions of the parameters they train.

Twin-Q (`q_loss`): squared errors to the soft TD target; truncation bootstraps (the buffer
stores the episode's real last observation as ``next_obs``) and only termination zeroes the next
value. Actor (`actor_loss`): CleanRL's ``alpha log pi - min Q`` plus CAPS's temporal term
``caps_lambda * mean((tanh(mu(s_t)) - tanh(mu(s_t+1)))^2)``, with ``s_t+1 = s_t`` where the
episode ended. Temperature (`temperature_loss`): CleanRL's autotune.

The networks are looked up as ``networks.<name>`` when traced, so a benchmark can swap
`networks.sample_action` for another distribution (`benchmarks.distributions`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from x8jax.agents.sac import networks
from x8jax.agents.sac.config import SACHyper


def q_loss(q_params, params, log_alpha, batch, hyper: SACHyper, key, layer_norm: bool = False):
    """Both heads' mean squared errors to the soft TD target, summed; aux: the mean Q.

    The target, ``r + gamma (1 - terminated) (min target Q - alpha log pi)`` at a fresh next
    action, carries no gradient. n-step transitions (`x8jax.agents.sac.train.n_step_transition`)
    bring their own return, bootstrap observation and ``gamma^m``."""
    bootstrap_obs = batch.get("bootstrap_obs", batch["next_obs"])
    discount = batch.get("gamma_n", hyper.gamma)
    next_action, next_log_prob = networks.sample_action(params["actor"], bootstrap_obs, key)
    next_q = networks.q_values(params["q_target"], bootstrap_obs, next_action, layer_norm)
    next_q = next_q.min(axis=0) - jnp.exp(log_alpha) * next_log_prob
    not_terminal = 1.0 - batch["terminated"].astype(next_q.dtype)
    target = jax.lax.stop_gradient(batch["reward"] + discount * not_terminal * next_q)
    q = networks.q_values(q_params, batch["obs"], batch["action"], layer_norm)
    return jnp.sum(jnp.mean((q - target) ** 2, axis=-1)), q.mean()


def actor_loss(actor_params, q_params, log_alpha, batch, hyper: SACHyper, key,
               layer_norm: bool = False):
    """``mean(alpha log pi - min Q)`` at a fresh action plus CAPS's temporal term; aux: that
    term. CAPS's next state is the state itself where the episode ended."""
    action, log_prob = networks.sample_action(actor_params, batch["obs"], key)
    q = networks.q_values(q_params, batch["obs"], action, layer_norm).min(axis=0)
    caps_next = jnp.where(batch["ended"][:, None], batch["obs"], batch["next_obs"])
    caps = jnp.mean((networks.deterministic_action(actor_params, batch["obs"])
                     - networks.deterministic_action(actor_params, caps_next)) ** 2)
    return jnp.mean(jnp.exp(log_alpha) * log_prob - q) + hyper.caps_lambda * caps, caps


def temperature_loss(log_alpha, actor_params, batch, hyper: SACHyper, key):
    """CleanRL's autotune loss ``mean(-alpha (log pi + target entropy))``, log pi held fixed."""
    _, log_prob = networks.sample_action(actor_params, batch["obs"], key)
    entropy_gap = jax.lax.stop_gradient(log_prob + hyper.target_entropy)
    return jnp.mean(-jnp.exp(log_alpha) * entropy_gap)
