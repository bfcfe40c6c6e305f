"""The paper's settings and the sweeps' budget presets, in one place that everything reads.

`PRESETS`: what a sweep itself needs per preset name (seeds trained together per run and
evaluation key sets per wind setting; the wind draws differ per key set, and their spread is
sampling noise the paper's single draw also carried). ``quick`` fits a 2-core CPU; ``paper``
is the paper's budget and 5 seeds; ``tiny`` is a smoke run of the whole pipeline in about a
minute (meaningless numbers), and every registered algorithm must have it (`REQUIRED`). Each
algorithm reads its own settings for a preset name from its config (``Config.PRESETS``).

`PAPER_SEEDS` and `CAPS_WEIGHT` are the paper's seeds and CAPS temporal weight.
"""

from __future__ import annotations

# The paper's seeds name the first five models' PRNG keys (another framework's random streams
# cannot be matched); further models get 10000 + i.
PAPER_SEEDS = (1, 2164, 2989, 4508, 6930)
CAPS_WEIGHT = 0.05  # the paper's CAPS temporal weight lambda_T, for every algorithm

PRESETS = {
    "tiny": {"seeds": 1, "key_sets": 1,
             "description": "smoke run of the pipeline; numbers meaningless"},
    # TD-MPC2 plans at every step, in training and in each of its 22 evaluations, so quick
    # flies one seed and one key set of it to keep the paper sweep within 45 minutes on 2 cores.
    "quick": {"seeds": 2, "seeds_per_controller": {"tdmpc2": 1},
              "key_sets": 4, "key_sets_per_controller": {"tdmpc2": 1},
              "description": "small budgets for a laptop CPU; indicative numbers"},
    "paper": {"seeds": 5, "key_sets": 4,
              "description": "the paper's budgets (750k steps) and 5 seeds"},
    # Ours: each agent's setting that reaches its quality fastest on a small machine (SAC's many
    # environments per update, docs/sac.md; TD-MPC2's, docs/tdmpc2.md; PPO's is the paper's).
    # TD-MPC2 plans at every decision, so each of its flights costs about 24 times PPO's (72 s
    # against 3 s per wind setting and key set on 2 cores, experiments/costs.py); it flies 2 key
    # sets per wind setting, the fewest that still measure their spread: 4 would add about 40
    # minutes to the paper sweep (32 more flights of its two wind-mix runs).
    "fast": {"seeds": 5, "key_sets": 4, "key_sets_per_controller": {"tdmpc2": 2},
             "description": "ours, not the paper's settings: each agent's fast setting"},
}
# The presets every trained algorithm's config must have, checked when it is registered: the
# smoke run the tests, `--preset tiny` and a newcomer's first sweep read. The others are looked
# up when a sweep asks for them (an unknown one is an error naming the config's presets).
REQUIRED = ("tiny",)


def check_preset(preset: str) -> None:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")


def model_seeds(n: int) -> tuple:
    """The seed integers of ``n`` models trained together (their PRNG keys' seeds)."""
    return tuple(PAPER_SEEDS[i] if i < len(PAPER_SEEDS) else 10_000 + i for i in range(n))


def seeds_for(preset: str, controller, requested: int | None = None) -> int:
    """Seeds trained together for ``controller`` (a registry entry) under ``preset``: 1 for a
    controller that is not trained, else ``requested`` (--seeds) or the preset's count."""
    if not controller.trained:
        return 1
    if requested is not None:
        return requested
    settings = PRESETS[preset]
    return settings.get("seeds_per_controller", {}).get(controller.name, settings["seeds"])


def key_sets_for(preset: str, controller, scenario: str, requested: int | None = None) -> int:
    """Evaluation key sets for one setting: 1 without wind (the protocol draws nothing random
    there), else ``requested`` (--key-sets) or the preset's count for ``controller``."""
    if scenario == "nominal":
        return 1
    if requested is not None:
        return requested
    settings = PRESETS[preset]
    return settings.get("key_sets_per_controller", {}).get(controller.name, settings["key_sets"])
