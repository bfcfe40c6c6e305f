"""Budget presets. ``quick`` fits this 2-core CPU; ``paper`` is the paper's budget and 5 seeds.

Each algorithm reads its own settings for a preset name from its config (see x8jax.agents);
this table holds what the sweep itself needs.
"""

PRESETS = {
    "quick": {"seeds": 2, "description": "small budgets for a laptop CPU; indicative numbers"},
    "paper": {"seeds": 5, "description": "the paper's budgets (750k steps) and 5 seeds"},
}
