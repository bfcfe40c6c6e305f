"""What the turbulence's four unit normals per frame cost, and what cheaper draws would save.

`AttitudeEnv.step` draws the frame's 4 normals from ``fold_in(key, 0)`` of each step's key
(threefry, the default PRNG; the same key as ``split(key)[0]``, which 0.2.0 took, in one hash
instead of two), with `x8jax.task.env.draw_turbulence_normals`. This times that draw alone at a
batch of environments, one scan of steps, against: 0.2.0's split, the 4 normals from the key
unsplit, a chunk of normals drawn once every ``--chunk`` steps, and the env's draw under JAX's
other PRNG implementations. Every draw starts from a key split into one per environment, as
training does (the chunked variant splits once per chunk, so it saves that too). Prints ns per
env step.

    python -m benchmarks.turbulence_normals --batch 1024 --steps 1000
"""

import argparse
import time

import jax
import jax.numpy as jnp

from x8jax.task.env import draw_turbulence_normals


def variants(chunk: int):
    """(name, per-environment draw from one key, steps one draw serves, PRNG implementation)."""
    env_draw = lambda key: draw_turbulence_normals(jax.random.fold_in(key, 0), jnp.float32)
    return [("fold_in, then 4 normals (the env's)", env_draw, 1, "threefry2x32"),
            ("split, then 4 normals (0.2.0's)",
             lambda key: jax.random.normal(jax.random.split(key)[0], (4,)), 1, "threefry2x32"),
            ("4 normals, key unsplit", lambda key: jax.random.normal(key, (4,)), 1,
             "threefry2x32"),
            (f"{4 * chunk} normals once every {chunk} steps",
             lambda key: jax.random.normal(key, (4 * chunk,)), chunk, "threefry2x32"),
            ("the env's draw, unsafe_rbg", env_draw, 1, "unsafe_rbg"),
            ("the env's draw, rbg", env_draw, 1, "rbg")]


def ns_per_env_step(draw, every: int, impl: str, batch: int, steps: int, repeats: int) -> float:
    def one_step(total, key):
        return total + jax.vmap(draw)(jax.random.split(key, batch)).sum(), None

    run = jax.jit(lambda key: jax.lax.scan(one_step, 0.0,
                                           jax.random.split(key, steps // every))[0])
    key = jax.random.key(0, impl=impl)
    run(key).block_until_ready()  # compile
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run(key).block_until_ready()
        best = min(best, time.perf_counter() - start)
    return best / (batch * steps) * 1e9


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=1000, help="steps per timed scan")
    parser.add_argument("--chunk", type=int, default=8, help="steps served by one chunked draw")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds (best of)")
    args = parser.parse_args(argv)
    for name, value in (("batch", args.batch), ("steps", args.steps), ("chunk", args.chunk),
                        ("repeats", args.repeats)):
        if value < 1:
            parser.error(f"--{name} must be at least 1, got {value}")
    if args.steps % args.chunk:
        parser.error(f"--steps ({args.steps}) must be a multiple of --chunk ({args.chunk})")
    print(f"batch {args.batch}, {args.steps} steps, jax {jax.__version__}, "
          f"{jax.devices()[0].platform}")
    for name, draw, every, impl in variants(args.chunk):
        ns = ns_per_env_step(draw, every, impl, args.batch, args.steps, args.repeats)
        print(f"{name:>36}: {ns:6.0f} ns per env step")


if __name__ == "__main__":
    main()
