"""The auto-reset of a gymnax-style environment: replace the episodes that ended in a step by
fresh ones, in one of two modes (`AUTO_RESETS`).

``"rows"`` (the default) computes a fresh episode only for the environments whose episode
ended, so a batch costs about what a step without reset costs; ``"select"`` computes it for
every environment on every step and selects it where an episode ended, at two to four times the
cost of a batched step, but differentiable. Both give each row the same episodes, to float
rounding: XLA compiles the two programs differently, and rounding differences grow along a
trajectory and through training. `x8jax.task.env.AttitudeEnv.step` is its step without reset
(``step_env``) followed by `reset_where`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

AUTO_RESETS = ("rows", "select")


def reset_where(fresh_episode, mode: str, done, key, params, obs, state):
    """``fresh_episode(key, params)`` (an ``(obs, state)`` pair) where ``done``, else
    ``(obs, state)``.

    ``mode="rows"`` computes the reset only where needed: a `lax.cond` for one
    environment and, under `vmap` (a custom batching rule), the finished rows gathered in
    blocks of ``max(1, batch // 16)`` and reset in a while loop, inside a `lax.cond` that
    skips it when no episode ended (an idle while loop costs a batch of one about two
    steps' time). Each row's reset is the one the row draws alone. ``fresh_episode`` derives
    its key inside, so only the finished rows pay for it (and a step whose noise key goes unused, no
    wind, derives none). Derivatives (forward and reverse) pass through the rows that
    keep running and treat a fresh episode as a constant. ``"select"`` computes the reset
    for every row and selects, and also differentiates the fresh episode with respect to
    ``params``."""
    if mode == "select":
        reset_obs, reset_state = fresh_episode(key, params)
        return jax.tree.map(lambda r, x: jnp.where(done, r, x), (reset_obs, reset_state),
                            (obs, state))

    @jax.custom_batching.custom_vmap
    def reset_finished(done, key, params, obs, state):
        return jax.lax.cond(done, lambda: fresh_episode(key, params), lambda: (obs, state))

    @reset_finished.def_vmap
    def reset_finished_rows(batch, in_batched, done, key, params, obs, state):
        done, key, obs, state = (
            jax.tree.map(lambda x, b: x if b else jnp.broadcast_to(x, (batch,) + x.shape),
                         tree, batched)
            for tree, batched in zip((done, key, obs, state),
                                     (in_batched[0], in_batched[1], *in_batched[3:])))
        params_batched = in_batched[2]
        params_axes = jax.tree.map(lambda b: 0 if b else None, params_batched)
        block = max(1, batch // 16)

        def reset_block(carry):
            pending, obs, state = carry
            rows = jnp.nonzero(pending, size=block, fill_value=batch)[0]
            taken = jnp.minimum(rows, batch - 1)
            row_params = jax.tree.map(lambda x, b: x[taken] if b else x, params,
                                      params_batched)
            new_obs, new_state = jax.vmap(fresh_episode, in_axes=(0, params_axes))(
                key[taken], row_params)
            put = lambda old, new: old.at[rows].set(new, mode="drop")
            return (pending.at[rows].set(False, mode="drop"), put(obs, new_obs),
                    jax.tree.map(put, state, new_state))

        def reset_blocks():
            return jax.lax.while_loop(lambda carry: jnp.any(carry[0]), reset_block,
                                      (done, obs, state))[1:]

        obs, state = jax.lax.cond(jnp.any(done), reset_blocks, lambda: (obs, state))
        return (obs, state), jax.tree.map(lambda _: True, (obs, state))

    # Reverse mode cannot pass the while loop, so the derivative is given: a finished row's
    # fresh episode is a constant (as APG's window resets are), a running row passes its
    # tangent through. The rule is linear in the tangents, so it transposes for `jax.grad`.
    @jax.custom_jvp
    def reset_rows(done, key, params, obs, state):
        return reset_finished(done, key, params, obs, state)

    @reset_rows.defjvp
    def reset_rows_jvp(primals, tangents):
        done = primals[0]
        keep = lambda t: (t if t.dtype == jax.dtypes.float0
                          else jnp.where(done, jnp.zeros_like(t), t))
        return reset_rows(*primals), jax.tree.map(keep, tangents[3:])

    return reset_rows(done, key, params, obs, state)
