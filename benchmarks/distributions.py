"""The policies' distributions, hand-written against distrax: speed, numerical safety, bits.

Usage: ``pip install -e ".[bench]"`` (distrax), then
``python -m benchmarks.distributions [--batches 256,4096] [--repeats 15] [--no-train]``.

* PPO's diagonal Gaussian (`networks.normal_log_prob` / `normal_entropy`) against
  ``distrax.MultivariateNormalDiag`` and ``distrax.Independent(distrax.Normal, 1)``;
* SAC's tanh-squashed Gaussian sample and log-prob (`sac.sample_action`'s core) against
  ``distrax.Transformed(<Gaussian>, distrax.Block(distrax.Tanh(), 1)).sample_and_log_prob``.

Speed: each jitted program evaluates the op ``INNER`` times in a ``lax.scan`` (inputs shifted
every time, so nothing is hoisted), forward and with the gradient; hand-written and distrax are
timed alternately in one process and the median per evaluation is printed. Safety: log-probs
and gradients at saturating means and extreme scales, and the log-prob of given actions near
+-1. Bits: the outputs compared element by element, and (unless ``--no-train``) PPO and SAC
``tiny`` trained with distrax patched in, leaf by leaf against the hand-written code.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from contextlib import contextmanager

import jax
import jax.numpy as jnp
import numpy as np

warnings.filterwarnings("ignore", category=DeprecationWarning)
import distrax  # noqa: E402  (its tensorflow_probability import warns)

from x8jax import make_params  # noqa: E402
from x8jax.agents import ppo, sac  # noqa: E402
from x8jax.agents.networks import normal_entropy, normal_log_prob  # noqa: E402

INNER = 1000  # evaluations per timed call (so that dispatch is negligible)
ACTION = 2


# --- the candidates: (mean, log_std, x or key) -> outputs ---------------------------------

def hand_gaussian(mean, log_std, x):
    return normal_log_prob(x, mean, log_std), normal_entropy(log_std)


def distrax_mvn(mean, log_std, x):
    dist = distrax.MultivariateNormalDiag(mean, jnp.exp(log_std))
    return dist.log_prob(x), dist.entropy()


def distrax_normal(mean, log_std, x):
    dist = distrax.Independent(distrax.Normal(mean, jnp.exp(log_std)), 1)
    return dist.log_prob(x), dist.entropy()


def hand_tanh_sample(mean, log_std, key):
    """`sac.sample_action` after the actor network."""
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)
    action = jnp.tanh(u)
    return action, normal_log_prob(u, mean, log_std) - jnp.sum(
        jnp.log(1.0 - action**2 + 1e-6), -1)


def tanh_gaussian(mean, log_std, base: str):
    gaussian = (distrax.MultivariateNormalDiag(mean, jnp.exp(log_std)) if base == "mvn" else
                distrax.Independent(distrax.Normal(mean, jnp.exp(log_std)), 1))
    return distrax.Transformed(gaussian, distrax.Block(distrax.Tanh(), 1))


def distrax_tanh_mvn(mean, log_std, key):
    return tanh_gaussian(mean, log_std, "mvn").sample_and_log_prob(seed=key)


def distrax_tanh_normal(mean, log_std, key):
    return tanh_gaussian(mean, log_std, "normal").sample_and_log_prob(seed=key)


def hand_tanh_log_prob(action, mean, log_std):
    """The hand-written formula for a given action (SAC itself never needs this)."""
    return normal_log_prob(jnp.arctanh(action), mean, log_std) - jnp.sum(
        jnp.log(1.0 - action**2 + 1e-6), -1)


def distrax_tanh_log_prob(action, mean, log_std):
    return tanh_gaussian(mean, log_std, "mvn").log_prob(action)


GAUSSIAN = {"hand": hand_gaussian, "distrax MVNDiag": distrax_mvn,
            "distrax Independent(Normal)": distrax_normal}
TANH = {"hand": hand_tanh_sample, "distrax Tanh(MVNDiag)": distrax_tanh_mvn,
        "distrax Tanh(Independent(Normal))": distrax_tanh_normal}


# --- speed ----------------------------------------------------------------------------------

def timed_program(fn, grad: bool, sampled: bool):
    """``INNER`` evaluations of ``fn`` (summed outputs, or their gradient in mean and log-std)
    in one jitted scan."""
    def scalar(mean, log_std, third):
        return sum(jnp.sum(out) for out in fn(mean, log_std, third))

    one = jax.grad(scalar, argnums=(0, 1)) if grad else scalar

    def program(mean, log_std, third):
        def body(total, i):
            shift = i.astype(mean.dtype) * 1e-3
            arg = jax.random.fold_in(third, i) if sampled else third + shift
            out = one(mean + shift, log_std, arg)
            return total + sum(jnp.sum(o) for o in jax.tree.leaves(out)), None
        return jax.lax.scan(body, jnp.zeros((), mean.dtype), jnp.arange(INNER))[0]

    return jax.jit(program)


def speed_rows(batches, repeats: int):
    rows = []
    for family, candidates, sampled in (("PPO Gaussian log-prob+entropy", GAUSSIAN, False),
                                        ("SAC tanh sample+log-prob", TANH, True)):
        for batch in batches:
            k_mean, k_std, k_x = jax.random.split(jax.random.PRNGKey(batch), 3)
            mean = jax.random.normal(k_mean, (batch, ACTION))
            log_std = jax.random.uniform(k_std, (batch, ACTION), minval=-2.0, maxval=0.5)
            third = k_x if sampled else jax.random.normal(k_x, (batch, ACTION))
            for grad in (False, True):
                programs = {name: timed_program(fn, grad, sampled)
                            for name, fn in candidates.items()}
                for program in programs.values():
                    program(mean, log_std, third).block_until_ready()  # compile
                times = {name: [] for name in programs}
                for _ in range(repeats):  # alternate, so load changes hit every candidate
                    for name, program in programs.items():
                        start = time.perf_counter()
                        program(mean, log_std, third).block_until_ready()
                        times[name].append((time.perf_counter() - start) / INNER * 1e6)
                hand = statistics.median(times["hand"])
                for name, ts in times.items():
                    rows.append((family + (" + grad" if grad else ""), batch, name,
                                 statistics.median(ts), statistics.median(ts) / hand))
    return rows


# --- numerical safety -----------------------------------------------------------------------

def finite(tree) -> bool:
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(tree))


def sac_like_objective(action, log_prob):
    """What SAC's losses differentiate through: the log-prob and the action (into the Q)."""
    return jnp.mean(log_prob) - jnp.mean(action)


def exact_tanh_log_prob(mean, log_std, key):
    """The squashed log-prob of `hand_tanh_sample`'s draw in float64, with the exact
    ``log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))``."""
    eps = np.asarray(jax.random.normal(key, mean.shape, mean.dtype), np.float64)
    mean, log_std = np.asarray(mean, np.float64), np.asarray(log_std, np.float64)
    u = mean + np.exp(log_std) * eps
    log_det = 2.0 * (np.log(2.0) - u - np.logaddexp(0.0, -2.0 * u))
    return np.sum(-0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi) - log_det, -1)


def safety_rows(batch: int = 256):
    """(case, candidate, outputs finite, gradients finite, note)."""
    rows, key = [], jax.random.PRNGKey(7)
    for mean_value in (0.0, 5.0, 20.0, 50.0):
        for log_std_value in (-5.0, 0.0, 2.0):
            mean = jnp.full((batch, ACTION), mean_value) * jnp.array([1.0, -1.0])
            log_std = jnp.full((batch, ACTION), log_std_value)
            exact = exact_tanh_log_prob(mean, log_std, key)
            for name, fn in TANH.items():
                out = jax.jit(fn)(mean, log_std, key)
                grads = jax.jit(jax.grad(lambda m, s: sac_like_objective(*fn(m, s, key)),
                                         argnums=(0, 1)))(mean, log_std)
                error = float(np.max(np.abs(np.asarray(out[1], np.float64) - exact)))
                rows.append((f"SAC sample, mean +-{mean_value:g}, log_std {log_std_value:g}",
                             name, finite(out), finite(grads),
                             f"max abs log-prob error (vs float64 exact) {error:.3g}"))
    for action_value in (0.99, 0.9999, 1.0 - 1e-7, 1.0):
        action = jnp.full((batch, ACTION), action_value, jnp.float32) * jnp.array([1.0, -1.0])
        mean, log_std = jnp.zeros((batch, ACTION)), jnp.zeros((batch, ACTION))
        for name, fn in (("hand (atanh)", hand_tanh_log_prob),
                         ("distrax Tanh(MVNDiag)", distrax_tanh_log_prob)):
            out = jax.jit(fn)(action, mean, log_std)
            grads = jax.jit(jax.grad(lambda m, s: jnp.mean(fn(action, m, s)),
                                     argnums=(0, 1)))(mean, log_std)
            rows.append((f"log-prob of given action +-{float(action[0, 0]):.8g}", name,
                         finite(out), finite(grads), f"log-prob {float(out[0]):.4g}"))
    for log_std_value in (-20.0, -5.0, 2.0):
        for distance in (1.0, 1e3):
            mean = jnp.zeros((batch, ACTION))
            log_std = jnp.full((batch, ACTION), log_std_value)
            x = jnp.full((batch, ACTION), distance)
            for name, fn in GAUSSIAN.items():
                out = jax.jit(fn)(mean, log_std, x)
                grads = jax.jit(jax.grad(lambda m, s: jnp.mean(fn(m, s, x)[0]),
                                         argnums=(0, 1)))(mean, log_std)
                rows.append((f"PPO log-prob, |x - mean| {distance:g}, log_std {log_std_value:g}",
                             name, finite(out), finite(grads), f"log-prob {float(out[0][0]):.6g}"))
    return rows


# --- bits -----------------------------------------------------------------------------------

def output_bit_rows(batch: int = 4096):
    """(family, candidate, fraction of bit-identical elements, max |difference|) per output."""
    k_mean, k_std, k_x, key = jax.random.split(jax.random.PRNGKey(3), 4)
    mean = jax.random.normal(k_mean, (batch, ACTION))
    log_std = jax.random.uniform(k_std, (batch, ACTION), minval=-5.0, maxval=2.0)
    x = jax.random.normal(k_x, (batch, ACTION))
    rows = []
    for family, candidates, third, names in (
            ("PPO Gaussian", GAUSSIAN, x, ("log-prob", "entropy")),
            ("SAC tanh", TANH, key, ("action", "log-prob"))):
        reference = jax.jit(candidates["hand"])(mean, log_std, third)
        for name, fn in candidates.items():
            if name == "hand":
                continue
            for label, ref, out in zip(names, reference, jax.jit(fn)(mean, log_std, third)):
                ref, out = np.asarray(ref), np.asarray(out)
                rows.append((f"{family} {label}", name, float(np.mean(ref == out)),
                             float(np.max(np.abs(ref - out)))))
    return rows


@contextmanager
def patched(module, **replacements):
    """``module``'s globals replaced for the duration (the trainers look them up when traced)."""
    saved = {name: getattr(module, name) for name in replacements}
    for name, value in replacements.items():
        setattr(module, name, value)
    try:
        yield
    finally:
        for name, value in saved.items():
            setattr(module, name, value)


def distrax_sample_action(actor_params, obs, key):
    mean, log_std = sac.actor_outputs(actor_params, obs)
    return distrax_tanh_normal(mean, log_std, key)


def distrax_log_prob(x, mean, log_std):
    return distrax.Independent(distrax.Normal(mean, jnp.exp(log_std)), 1).log_prob(x)


def distrax_entropy(log_std):
    return distrax.Independent(distrax.Normal(jnp.zeros_like(log_std), jnp.exp(log_std)),
                               1).entropy()


def train_bit_rows():
    """(algorithm, leaves, differing leaves, final eval RMSE hand, distrax) for ``tiny``."""
    env_params = make_params("nominal", max_steps=300)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in (1, 2164)])
    rows = []
    for name, module, config, patch_target, patch in (
            ("ppo", ppo, ppo.PPOConfig.preset("tiny"), ppo,
             {"normal_log_prob": distrax_log_prob, "normal_entropy": distrax_entropy}),
            ("ppo, entropy only", ppo, ppo.PPOConfig.preset("tiny"), ppo,
             {"normal_entropy": distrax_entropy}),
            ("sac", sac, sac.SACConfig.preset("tiny"), sac.networks,
             {"sample_action": distrax_sample_action})):
        hand = jax.device_get(jax.jit(jax.vmap(module.make_train(config, env_params)))(keys))
        with patched(patch_target, **patch):
            swapped = jax.device_get(
                jax.jit(jax.vmap(module.make_train(config, env_params)))(keys))
        differing = [jax.tree_util.keystr(path) for (path, a), b in zip(
            jax.tree_util.tree_flatten_with_path(hand)[0], jax.tree.leaves(swapped), strict=True)
            if not np.array_equal(a, b, equal_nan=True)]
        rmse = lambda out: np.asarray(out["metrics"]["eval_rmse"])[:, -1]
        rows.append((name, len(jax.tree.leaves(hand)), differing, rmse(hand), rmse(swapped)))
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", default="256,4096")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--no-train", action="store_true",
                        help="skip training PPO and SAC tiny with distrax patched in")
    args = parser.parse_args(argv)
    print(f"jax {jax.__version__}, distrax {distrax.__version__}, device "
          f"{jax.devices()[0].device_kind}; median of {args.repeats} calls of {INNER} "
          f"evaluations each\n")
    print("| op | batch | implementation | us per evaluation | vs hand |\n"
          "|---|---:|---|---:|---:|")
    for op, batch, name, us, ratio in speed_rows([int(b) for b in args.batches.split(",")],
                                                 args.repeats):
        print(f"| {op} | {batch} | {name} | {us:.1f} | {ratio:.2f}x |")
    print("\n| case | implementation | values finite | gradients finite | note |\n"
          "|---|---|---|---|---|")
    for case, name, values_ok, grads_ok, note in safety_rows():
        print(f"| {case} | {name} | {values_ok} | {grads_ok} | {note} |")
    print("\n| output | distrax implementation | bit-identical to hand | max abs difference |\n"
          "|---|---|---:|---:|")
    for output, name, fraction, diff in output_bit_rows():
        print(f"| {output} | {name} | {fraction:.1%} | {diff:.3g} |")
    if not args.no_train:
        print("\n| tiny training | leaves | bit-identical | differing (first 3) | final eval RMSE "
              "hand | with distrax |\n|---|---:|---:|---|---|---|")
        for name, leaves, differing, hand, swapped in train_bit_rows():
            print(f"| {name} | {leaves} | {leaves - len(differing)} | "
                  f"{' '.join(differing[:3])} | {np.round(hand, 6)} | {np.round(swapped, 6)} |")


if __name__ == "__main__":
    main()
