"""Budget presets. ``quick`` fits a 2-core CPU; ``paper`` is the paper's budget and 5 seeds;
``tiny`` is a smoke run of the whole pipeline in about a minute (meaningless numbers).

Each algorithm reads its own settings for a preset name from its config (see x8jax.agents);
this table holds what the sweep itself needs: seeds per run, and evaluation key sets per wind
setting (the wind draws differ per key set; their spread is sampling noise the paper's single
draw also carried).
"""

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
    "fast": {"seeds": 5, "key_sets": 4,
             "description": "ours, not the paper's settings: each agent's fast setting"},
}


def seeds_for(preset: str, controller, requested: int | None = None) -> int:
    """Seeds trained together for ``controller`` (a `Controller`) under ``preset``: 1 for a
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
