"""The paper's PID under other readings of its inputs, on the no-wind reference sets.

Our PID reads everything from the observation, whose first error of an episode is relative to
(0, 0) (the paper's environment; the learned agents see the same and fly the paper's numbers to
four digits). This flies the other readings a PID implementation could have made, to see which
one the paper's PID row (0.0229 / 0.0612 / 0.2010) points to: the target handed to the PID (the
true error from the first step on, with the observation's integral or its own), the derivative
on the Euler angles' rates instead of the body rates, and the action one step late. Gravity
9.7784 m/s^2 is JSBSim's effective gravity at the paper's start (docs/results/2026-12-13-pid.md).

    python -m benchmarks.pid_first_step
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from experiments.paper_values import NO_WIND
from x8jax import make_params, targets_rad
from x8jax.task.evaluate import episode_metrics, rollout, summarize_episodes
from x8jax.task.policies import PIDGains, Policy, pid_act
from x8jax.task.scenarios import fixed_target

GAINS = PIDGains()
DT = 0.01


def pid_law(obs, error, integral, rate):
    """Our PID (`pid_act`) flying ``obs`` with its error, integral and rate read otherwise."""
    return pid_act(GAINS, (), obs.at[6:8].set(error).at[12:14].set(integral).at[3:5].set(rate),
                   None)[0]


def euler_rates(obs):
    """(d phi / dt, d theta / dt) from the body rates and the attitude."""
    phi, theta, p, q, r = obs[0], obs[1], obs[3], obs[4], obs[5]
    return jnp.stack([p + (q * jnp.sin(phi) + r * jnp.cos(phi)) * jnp.tan(theta),
                      q * jnp.cos(phi) - r * jnp.sin(phi)])


def reading(true_first_error=False, own_integral=False, rate=lambda obs: obs[3:5],
            late=False) -> Policy:
    """A PID whose parameters are the episode's target; its state: (own integral, first step?,
    the action it holds back when ``late``)."""
    def init(key):
        del key
        return jnp.zeros(2), jnp.array(True), jnp.zeros(2)

    def act(target, state, obs, key):
        del key
        integral, first, held = state
        error = jnp.where(first & true_first_error, target - obs[0:2], obs[6:8])
        integral = integral + error * DT
        u = pid_law(obs, error, integral if own_integral else obs[12:14], rate(obs))
        return (held, (integral, jnp.array(False), u)) if late else (
            u, (integral, jnp.array(False), held))
    return Policy(init=init, act=act)


READINGS = {
    "the observation (ours)": reading(),
    "the true error at the first step": reading(true_first_error=True),
    "the true error and its own integral": reading(true_first_error=True, own_integral=True),
    "Euler-angle rates for the derivative": reading(rate=euler_rates),
    "the action one step late": reading(late=True),
}


def fly(policy: Policy, params, refs: str) -> float:
    """Avg RMSE of the 25 targets of ``refs``, each episode given its target as parameters."""
    targets = jnp.asarray(targets_rad(refs), params.target_low.dtype)
    keys = jax.random.split(jax.random.PRNGKey(0), targets.shape[0])
    one = lambda target, key: rollout(policy, target, fixed_target(params, target), key, 2000)
    return float(summarize_episodes(episode_metrics(jax.jit(jax.vmap(one))(targets, keys)))["rmse"])


def main() -> None:
    paper = {refs: NO_WIND["pid", "base"][refs][0] for refs in ("easy", "medium", "hard")}
    print("| PID reads | gravity | " + " | ".join(paper) + " |\n|---|---|---|---|---|")
    print("| the paper | | " + " | ".join(f"{v:.4f}" for v in paper.values()) + " |")
    for gravity in (None, 9.7784):
        params = make_params("nominal", "off")
        if gravity is not None:
            params = params.replace(x8=params.x8.replace(gravity=gravity))
        for name, policy in READINGS.items():
            cells = [f"{r:.4f} ({100 * (r / paper[refs] - 1):+.1f} %)"
                     for refs, r in ((refs, fly(policy, params, refs)) for refs in paper)]
            print(f"| {name} | {gravity or 'ours'} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
