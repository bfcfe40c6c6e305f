"""TD-MPC2's two losses on a batch of H-step subsequences.

World model (encoder, dynamics, reward, Q heads): from z_0 = enc(o_0) roll z_{t+1} = dyn(z_t,
a_t) and regress, weighted by rho^t and divided by H: consistency of z_{t+1} with enc(o_{t+1})
(no gradient), reward two-hot cross-entropy, and for every Q head the cross-entropy against
r_t + gamma min(two random target heads)(next_z_t, pi(next_z_t)); total = 20 consistency +
0.1 reward + 0.1 value / num_q. With ``td_steps`` n > 1 (ours) the value target is the n-step
one, sum_k<n gamma^k r_{t+k} + gamma^n min Q(z_{t+n}, pi), cut at an episode end; the batch's
windows then run n - 1 steps past the horizon.

Policy prior: on the rolled latents (no gradient), maximise Q/S - entropy_coef log pi, where Q is
the mean of two random heads, log pi the prior's log-probability with its Gaussian part scaled by
the action dimension (`world_model.policy_prior`, as the paper's TD-MPC2 code), and S the running
average (tau) of the 5-95 percentile range of Q at t = 0, each range clamped at 1 before it
enters the average (as the reference); CAPS optionally adds caps_coef times the mean squared change of the prior's deterministic action
between consecutive latents (``mask`` (H, B) marks the pairs inside one episode).

Steps after an episode boundary inside a subsequence carry ``mask`` 0 and drop out of the
world-model loss.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from x8jax.agents.tdmpc2 import world_model as wm
from x8jax.agents.tdmpc2.config import TDMPC2Config


class Batch(NamedTuple):
    """Windows of W = horizon + td_steps - 1 steps (the model rolls the first horizon)."""
    obs: jnp.ndarray  # (W + 1, B, obs): o_0 and the true next observation of each step
    action: jnp.ndarray  # (W, B, A)
    reward: jnp.ndarray  # (W, B)
    mask: jnp.ndarray  # (W, B) 1 while the step belongs to the episode of step 0


def rho_weights(config: TDMPC2Config, length: int, dtype):
    return jnp.power(jnp.asarray(config.rho, dtype), jnp.arange(length, dtype=dtype))


def td_targets(config: TDMPC2Config, params, target_q, next_z, reward, mask, key):
    """(H, B) targets of the first H steps: the discounted rewards of up to ``td_steps`` steps
    inside the episode, then gamma^m min(two random target heads)(z, a ~ pi(z)) at the latent
    after the m-th (episodes never terminate: truncation always bootstraps)."""
    k_pi, k_heads = jax.random.split(key)
    horizon = config.horizon
    returns, discount = jnp.zeros_like(reward[:horizon]), jnp.ones_like(reward[:horizon])
    steps = jnp.zeros(returns.shape, jnp.int32)
    for k in range(config.td_steps):  # mask is 1 up to the window's first episode end
        live = mask[k:k + horizon]
        returns = returns + discount * live * reward[k:k + horizon]
        discount = discount * jnp.where(live > 0, config.gamma, 1.0)
        steps = steps + (live > 0)
    last = jnp.arange(horizon)[:, None] + jnp.maximum(steps, 1) - 1
    z = jnp.take_along_axis(next_z, last[..., None], axis=0)
    action = wm.policy_prior(config, params["policy"], z, k_pi).action
    return returns + discount * wm.q_pair(config, target_q, z, action, k_heads).min(0)


def world_model_loss(model_params, policy_params, target_q, batch: Batch, config: TDMPC2Config,
                     key):
    """(total, (latents (H + 1, B, L), per-term losses)) of the world model's parameters."""
    k_td, k_dropout = jax.random.split(key)
    params = {**model_params, "policy": policy_params}
    horizon, dtype = config.horizon, batch.reward.dtype
    rho = rho_weights(config, horizon, dtype)
    next_z_all = jax.lax.stop_gradient(wm.encode(config, params, batch.obs[1:]))
    td = jax.lax.stop_gradient(td_targets(config, params, target_q, next_z_all, batch.reward,
                                          batch.mask, k_td))
    next_z = next_z_all[:horizon]
    batch = Batch(obs=batch.obs[:horizon + 1], action=batch.action[:horizon],
                  reward=batch.reward[:horizon], mask=batch.mask[:horizon])

    latents = [wm.encode(config, params, batch.obs[0])]
    for t in range(horizon):  # unrolled: H is small, and it compiles faster than a scan
        latents.append(wm.next_latent(config, params, latents[-1], batch.action[t]))
    latents = jnp.stack(latents)
    rolled = latents[1:]

    def weighted(per_step):  # (H, B) -> sum_t rho^t mean_b(mask * loss)
        return jnp.sum(rho * jnp.mean(batch.mask * per_step, axis=-1))

    consistency = weighted(jnp.mean(jnp.square(rolled - next_z), axis=-1)) / horizon
    reward_ce = wm.soft_cross_entropy(
        config, wm.reward_logits(params, latents[:-1], batch.action), batch.reward)
    reward_loss = weighted(reward_ce) / horizon
    q_logits = wm.q_logits_all(params["q"], latents[:-1], batch.action, config.q_dropout,
                               k_dropout)
    value_ce = wm.soft_cross_entropy(config, q_logits, td[None]).sum(axis=0)
    value_loss = weighted(value_ce) / (horizon * config.num_q)
    total = (config.consistency_coef * consistency + config.reward_coef * reward_loss
             + config.value_coef * value_loss)
    terms = {"consistency": consistency, "reward_loss": reward_loss, "value_loss": value_loss}
    return total, (latents, terms)


def percentile_range(values):
    low, high = jnp.percentile(values, jnp.array([5.0, 95.0], values.dtype))
    return high - low


def running_scale(config: TDMPC2Config, scale, values):
    """The scale moved by tau towards this batch's 5-95 % range, clamped at 1 first (so the
    scale, starting at 1, never falls below 1)."""
    batch_range = jnp.maximum(jax.lax.stop_gradient(percentile_range(values)), 1.0)
    return scale + config.tau * (batch_range - scale)


def policy_loss(policy_params, q_params, latents, mask, scale, config: TDMPC2Config, key):
    """(loss, (new running scale, per-term values)) of the policy prior's parameters."""
    k_pi, k_heads, k_dropout = jax.random.split(key, 3)
    latents = jax.lax.stop_gradient(latents)
    q_params = jax.lax.stop_gradient(q_params)
    prior = wm.policy_prior(config, policy_params, latents, k_pi)
    q = wm.q_pair(config, q_params, latents, prior.action, k_heads, k_dropout).mean(axis=0)
    new_scale = running_scale(config, scale, q[0])
    objective = q / new_scale - config.entropy_coef * prior.scaled_log_prob
    rho = rho_weights(config, latents.shape[0], latents.dtype)
    loss = jnp.mean(rho * -objective.mean(axis=-1))
    change = jnp.square(prior.mean_action[1:] - prior.mean_action[:-1]).mean(axis=-1)
    smoothness = jnp.mean(mask * change)  # pairs across an episode boundary count as 0
    if config.caps_coef > 0:
        loss = loss + config.caps_coef * smoothness
    pre_tanh = jnp.mean(rho * jnp.square(prior.mean).mean(axis=(-2, -1)))
    if config.prior_mean_coef > 0:
        loss = loss + config.prior_mean_coef * pre_tanh
    terms = {"pi_loss": loss, "entropy": -prior.log_prob.mean(), "q_scale": new_scale,
             "prior_smoothness": smoothness, "prior_pre_tanh": pre_tanh}
    return loss, (new_scale, terms)
