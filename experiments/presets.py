"""Budget presets. ``quick`` fits a 2-core CPU; ``paper`` is the paper's budget and 5 seeds;
``tiny`` is a smoke run of the whole pipeline in about a minute (meaningless numbers).

Each algorithm reads its own settings for a preset name from its config (see x8jax.agents);
this table holds what the sweep itself needs.
"""

PRESETS = {
    "tiny": {"seeds": 1, "description": "smoke run of the pipeline; numbers meaningless"},
    "quick": {"seeds": 2, "description": "small budgets for a laptop CPU; indicative numbers"},
    "paper": {"seeds": 5, "description": "the paper's budgets (750k steps) and 5 seeds"},
}
