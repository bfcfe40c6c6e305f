"""MPPI over the learned latent model, and the policies the evaluation flies.

Each call (one observation): encode it; roll ``num_pi_trajs`` action sequences of the policy
prior through the dynamics; start from the previous call's mean shifted one step (zero at an
episode start; with ``plan_start="prior"``, ours, from the prior's deterministic sequence) and
std ``max_std``; then ``iterations`` times: sample the remaining sequences
around the mean, clamp to [-1, 1], put the prior's sequences in front, score each sequence by
sum_t gamma^t R(z_t, a_t) + gamma^H Q(z_H, pi(z_H)), keep the top ``num_elites``, weight them by
exp(temperature (v - max v)) and refit mean and std (std clamped to [min_std, max_std]). The
action is the first step of one elite drawn with the weights, plus std[0] N(0, 1) noise when
training, clamped; in evaluation with ``eval_action="mean"`` (ours) it is the first step of the
weighted mean of the elites instead. The final mean is returned for the next call's warm start.

Training plans with the config's planner sizes; the evaluation policy `planner_policy` with its
``eval_`` sizes (`TDMPC2Config.for_evaluation`). `evaluation_policy` is what the registry and
the sweeps fly: that planner, or with ``eval_action="prior"`` (ours) the policy prior alone.
With ``action_repeat`` k > 1 (ours) both policies decide every k steps and hold the action in
between, as the model was trained.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from x8jax.agents.tdmpc2.config import TDMPC2Config
from x8jax.agents.tdmpc2.world_model import (ModelFunctions, encode, model_functions,
                                              prior_mean_action)
from x8jax.task.env import ACTION_SIZE
from x8jax.task.evaluate import evaluate_policy
from x8jax.task.policies import Policy
from x8jax.task.scenarios import make_params


def sequence_values(config: TDMPC2Config, model: ModelFunctions, params, z, actions, key):
    """Discounted model return of each (n, H, A) action sequence from latent z, plus the value."""
    k_prior, k_value = jax.random.split(key)
    latents = jnp.broadcast_to(z, (actions.shape[0],) + z.shape)
    value, discount = jnp.zeros(actions.shape[:1], z.dtype), 1.0
    for t in range(config.horizon):
        value = value + discount * model.reward(params, latents, actions[:, t])
        latents = model.next(params, latents, actions[:, t])
        discount = discount * config.gamma
    final_action = model.prior_action(params, latents, k_prior)
    return value + discount * model.value(params, latents, final_action, k_value)


def prior_sequences(config: TDMPC2Config, model: ModelFunctions, params, z, key):
    """(num_pi_trajs, H, A) action sequences of the policy prior rolled through the dynamics."""
    latents = jnp.broadcast_to(z, (config.num_pi_trajs,) + z.shape)
    actions = []
    for t, k in enumerate(jax.random.split(key, config.horizon)):
        actions.append(model.prior_action(params, latents, k))
        if t < config.horizon - 1:
            latents = model.next(params, latents, actions[-1])
    return jnp.stack(actions, axis=1)


def prior_mean_sequence(config: TDMPC2Config, model: ModelFunctions, params, z):
    """(H, A) deterministic actions of the policy prior, tanh(mean), rolled through the
    dynamics: where ``plan_start="prior"`` centres the search."""
    actions = []
    for t in range(config.horizon):
        actions.append(model.prior_mean_action(params, z))
        if t < config.horizon - 1:
            z = model.next(params, z, actions[-1])
    return jnp.stack(actions)


def mppi_iteration(config: TDMPC2Config, model: ModelFunctions, params, z, prior_actions,
                   mean, std, key):
    """One refit: sample around (mean, std), score with the prior's sequences in front, keep
    the elites; returns (mean, std, elite weights, elites)."""
    k_sample, k_value = jax.random.split(key)
    num_random = config.num_samples - config.num_pi_trajs
    noise = jax.random.normal(k_sample, (num_random,) + mean.shape, mean.dtype)
    actions = jnp.concatenate([prior_actions, jnp.clip(mean + std * noise, -1.0, 1.0)])
    values = jnp.nan_to_num(sequence_values(config, model, params, z, actions, k_value))
    elite_values, elite_index = jax.lax.top_k(values, config.num_elites)
    elites = actions[elite_index]
    score = jnp.exp(config.temperature * (elite_values - elite_values[0]))
    score = score / score.sum()
    mean = jnp.einsum("e,eha->ha", score, elites)
    std = jnp.sqrt(jnp.einsum("e,eha->ha", score, jnp.square(elites - mean)))
    return mean, std.clip(config.min_std, config.max_std), score, elites


def plan(config: TDMPC2Config, model: ModelFunctions, params, obs, previous_mean, key,
         explore: bool):
    """(action (A,), mean (H, A)) for one observation; ``explore`` adds the training noise,
    and without it ``config.eval_action`` picks a drawn elite or the weighted mean."""
    k_prior, k_iterations, k_choice, k_noise = jax.random.split(key, 4)
    z = model.encode(params, obs)
    dtype = z.dtype
    prior_actions = prior_sequences(config, model, params, z, k_prior)
    if config.plan_start == "prior":
        mean = prior_mean_sequence(config, model, params, z)
    else:
        mean = jnp.concatenate([previous_mean[1:], jnp.zeros_like(previous_mean[:1])])
    mean = mean.astype(dtype)
    std = jnp.full_like(mean, config.max_std)

    def iteration(carry, k):
        mean, std, _, _ = carry
        return mppi_iteration(config, model, params, z, prior_actions, mean, std, k), None

    elites0 = jnp.zeros((config.num_elites,) + mean.shape, dtype)
    score0 = jnp.zeros((config.num_elites,), dtype)
    (mean, std, score, elites), _ = jax.lax.scan(
        iteration, (mean, std, score0, elites0), jax.random.split(k_iterations, config.iterations))
    chosen = jax.random.categorical(k_choice, jnp.log(score))
    action = elites[chosen, 0]
    if not explore and config.eval_action == "mean":
        action = mean[0]
    if explore:
        action = action + std[0] * jax.random.normal(k_noise, action.shape, dtype)
    return jnp.clip(action, -1.0, 1.0), mean


def initial_mean(config: TDMPC2Config, dtype=None):
    """The planner's mean at an episode start (H, A) zeros; it is the planner policy's state."""
    return jnp.zeros((config.horizon, ACTION_SIZE), jnp.zeros(()).dtype if dtype is None else dtype)


def held(policy: Policy, repeat: int) -> Policy:
    """``policy`` deciding every ``repeat`` steps and repeating its action in between (the
    state adds the held action and a step count); ``policy`` itself when ``repeat`` is 1.

    The step count starts as a constant and never depends on the episode, so under `vmap`
    (episodes batched) it stays unbatched and the choice stays a `lax.cond`: only decision steps
    pay for a plan (measured: 50 episodes of 400 steps in 3.3 s with ``repeat`` 2 against 6.2 s
    with 1, `tiny`). The held action is what makes it the same controller as in training."""
    if repeat == 1:
        return policy

    def init(key):
        return policy.init(key), jnp.zeros((ACTION_SIZE,)), jnp.zeros((), jnp.int32)

    def act(params, state, obs, key):
        inner, action, count = state

        def decide(_):
            new_action, new_inner = policy.act(params, inner, obs, key)
            return new_action.astype(action.dtype), new_inner

        action, inner = jax.lax.cond(count % repeat == 0, decide, lambda _: (action, inner),
                                     None)
        return action, (inner, action, count + 1)

    return Policy(init=init, act=act)


@functools.lru_cache(maxsize=None)
def planner_policy(config: TDMPC2Config) -> Policy:
    """The planner in evaluation mode (no exploration noise, the ``eval_`` planner sizes) as a
    `Policy`; params = the model's.

    The policy state is the planner's mean, carried from step to step. Cached per config so the
    evaluation's compiled rollout is reused.
    """
    evaluation = config.for_evaluation()
    model = model_functions(evaluation)

    def act(params, mean, obs, key):
        return plan(evaluation, model, params, obs, mean, key, explore=False)

    return held(Policy(init=lambda key: initial_mean(config), act=act), config.action_repeat)


@functools.lru_cache(maxsize=None)
def prior_policy(config: TDMPC2Config) -> Policy:
    """The policy prior alone, acting tanh(mean(enc(obs))): to measure what CAPS changes, and
    what the evaluation flies with ``eval_action="prior"``."""
    def act(params, policy_state, obs, key):
        return prior_mean_action(params["policy"], encode(config, params, obs)), policy_state

    return held(Policy(init=lambda key: (), act=act), config.action_repeat)


def evaluation_policy(config: TDMPC2Config) -> Policy:
    """What TD-MPC2 is evaluated as: the planner (`planner_policy`), or the policy prior alone
    (`prior_policy`) with ``eval_action="prior"`` (ours, docs/tdmpc2.md)."""
    return prior_policy(config) if config.eval_action == "prior" else planner_policy(config)


def prior_nominal_metrics(config: TDMPC2Config, params_batch) -> dict:
    """The policy prior flown alone on the no-wind easy and medium targets: its RMSE and
    actuation fluctuation, the mean of the two sets (what CAPS acts on; the planner is
    evaluated as the policy itself)."""
    runs = [evaluate_policy(prior_policy(config), params_batch, make_params("nominal"), refs)
            for refs in ("easy", "medium")]
    return {"prior_nominal_rmse": sum(m["rmse"] for m in runs) / 2,
            "prior_nominal_fluct": sum(m["fluct"] for m in runs) / 2}
