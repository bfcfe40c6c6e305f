"""How saturated each TD-MPC2 model's policy prior flies, per seed.

The prior flies four easy targets alone (tanh of its mean, key 0). Along those flights this gives
three numbers per seed: the median |mean| before tanh, the fraction of entries past 1.83 (where
|tanh| > 0.95 and tanh's slope is below 0.1), and the mean |action change| per frame. A seed whose
prior has locked into a bang-bang cycle shows a median near 2 and changes near 0.2
(docs/results/2026-12-25-tdmpc2-avp-saturation.md).

    python -m benchmarks.tdmpc2_saturation RUN_DIR/policy [RUN_DIR/policy ...]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from x8jax import make_params, targets_rad
from x8jax.agents.checkpoint import load_policy
from x8jax.agents.tdmpc2 import TDMPC2Config, prior_policy
from x8jax.agents.tdmpc2.world_model import apply_mlp, encode
from x8jax.task.evaluate import rollout_targets

SATURATED = 1.83  # |tanh(1.83)| = 0.95


def seed_saturation(config, params, targets) -> tuple:
    """(median |pre-tanh mean|, fraction saturated, mean |action change| per frame) of one model."""
    obs, actions = rollout_targets(prior_policy(config), params, make_params("nominal"), targets,
                                   jax.random.PRNGKey(0), 2000,
                                   record=lambda obs, state, action, info, alive: (obs, action))
    latents = encode(config, params, obs.reshape(-1, obs.shape[-1]))
    mean = np.abs(np.asarray(jnp.split(apply_mlp(params["policy"], latents), 2, axis=-1)[0]))
    change = np.abs(np.diff(np.asarray(actions), axis=1)).mean()
    return float(np.median(mean)), float((mean > SATURATED).mean()), float(change)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policies", nargs="+", help="saved TD-MPC2 policy folders")
    args = parser.parse_args(argv)
    targets = jnp.asarray(targets_rad("easy")[:4])
    print("| run | per seed: median abs(mean) / saturated / abs(change) per frame |\n|---|---|")
    for path in args.policies:
        saved = load_policy(path)
        if not isinstance(saved.config, TDMPC2Config):
            raise SystemExit(f"{path}: a {type(saved.config).__name__} policy, not TD-MPC2's")
        n = jax.tree.leaves(saved.params)[0].shape[0]
        cells = [seed_saturation(saved.config, jax.tree.map(lambda x, i=i: x[i], saved.params),
                                 targets) for i in range(n)]
        name = path.rstrip("/").removesuffix("/policy").rsplit("/", 1)[-1]
        print(f"| {name} | " + " · ".join(f"{m:.2f} / {s:.2f} / {c:.4f}" for m, s, c in cells)
              + " |")


if __name__ == "__main__":
    main()
