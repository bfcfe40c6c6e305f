"""The paper's published numbers (Olivares et al. 2024), for tables beside ours.

Avg RMSE [rad] and actuation fluctuation [rad/step] per (controller, variant, scenario, level,
refs); RMSE SEM where the paper gives it. Keys use this project's names: the wind levels are
`x8jax.sim.wind.LEVELS`, the reference sets `x8jax.task.targets.REFERENCE_SETS`.
"""

from x8jax.sim.wind import LEVELS
from x8jax.task.targets import WIND_REFERENCE_SETS

# (controller, variant) -> refs -> (rmse, rmse_sem, fluct), no wind (Tables 5 and 6).
NO_WIND = {
    ("pid", "base"): {"easy": (0.0229, None, 0.00040), "medium": (0.0612, None, 0.00093),
                      "hard": (0.2010, None, 0.00166)},
    ("ppo", "base"): {"easy": (0.0313, 0.0013, 0.00615), "medium": (0.0745, 0.0011, 0.03337),
                      "hard": (0.1578, 0.0248, 0.05537)},
    ("ppo", "caps"): {"easy": (0.0295, 0.0012, 0.00353), "medium": (0.0716, 0.0018, 0.02588),
                      "hard": (0.1917, 0.0468, 0.04556)},
    ("ppo", "avp"): {"easy": (0.0344, 0.0007, 0.13545), "medium": (0.0812, 0.0036, 0.14015),
                     "hard": (0.1380, 0.0082, 0.13479)},
    ("sac", "base"): {"easy": (0.0627, 0.0128, 0.09739), "medium": (0.0701, 0.0038, 0.10409),
                      "hard": (0.1115, 0.0065, 0.12001)},
    ("sac", "caps"): {"easy": (0.0562, 0.0064, 0.00464), "medium": (0.0796, 0.0084, 0.00603),
                      "hard": (0.1228, 0.0117, 0.01442)},
    ("sac", "avp"): {"easy": (0.0504, 0.0085, 0.00345), "medium": (0.0803, 0.0064, 0.00654),
                     "hard": (0.1514, 0.0339, 0.01197)},
    ("tdmpc2", "base"): {"easy": (0.0226, 0.0014, 0.04532), "medium": (0.0535, 0.0006, 0.04217),
                         "hard": (0.0910, 0.0069, 0.06018)},
    ("tdmpc2", "avp"): {"easy": (0.0199, 0.0001, 0.00538), "medium": (0.0517, 0.0001, 0.00547),
                        "hard": (0.0809, 0.0003, 0.00597)},
}

# (controller, variant) -> (rmse, rmse_sem) of Table 5's "nominal" column: the mean of easy and
# medium over the same seeds, with the paper's SEM of that mean (PID is one run).
TABLE5_NOMINAL = {("pid", "base"): (0.0420, 0.0), ("ppo", "base"): (0.0529, 0.0012),
                  ("sac", "base"): (0.0664, 0.0083), ("tdmpc2", "base"): (0.0381, 0.0010)}

# The reference sets the paper flies under wind (Figures 4 and 5): easy and medium.
WIND_REFS = WIND_REFERENCE_SETS

# controller -> refs (WIND_REFS) -> avg RMSE per level (LEVELS; Figures 4 and 5). PPO and SAC
# with CAPS, TD-MPC AVP.
TURBULENCE = {
    "pid": {"easy": (0.0284, 0.0324, 0.0364, 0.0512), "medium": (0.0701, 0.0725, 0.0774, 0.0938)},
    "ppo": {"easy": (0.0325, 0.0348, 0.0368, 0.0469), "medium": (0.0810, 0.0848, 0.0877, 0.0988)},
    "sac": {"easy": (0.0731, 0.0701, 0.0714, 0.0800), "medium": (0.0917, 0.0954, 0.0990, 0.1090)},
    "tdmpc2": {"easy": (0.0259, 0.0294, 0.0327, 0.0454),
               "medium": (0.0768, 0.0931, 0.1119, 0.0901)},
}
GUSTS = {
    "pid": {"easy": (0.0229, 0.0316, 0.0701, 0.1950), "medium": (0.0612, 0.0654, 0.0856, 0.1872)},
    "ppo": {"easy": (0.0338, 0.0385, 0.0689, 0.2039), "medium": (0.0787, 0.0823, 0.0988, 0.1830)},
    "sac": {"easy": (0.1737, 0.1898, 0.2167, 0.3168), "medium": (0.2673, 0.2560, 0.2857, 0.3811)},
    "tdmpc2": {"easy": (0.0355, 0.0647, 0.1111, 0.2483),
               "medium": (0.0677, 0.0864, 0.1219, 0.2290)},
}
# PID fluctuation under wind, easy references, per level.
PID_FLUCT_EASY = {"gusts": (0.00040, 0.00102, 0.00175, 0.00265),
                  "turbulence": (0.00051, 0.00170, 0.00225, 0.00380)}
WIND_VARIANT = {"pid": "base", "ppo": "caps", "sac": "caps", "tdmpc2": "avp"}


def beyond_the_paper(controller: str) -> bool:
    """Whether the paper did not fly ``controller`` (the registry's ``in_paper`` flag: the LQR,
    the oracle MPPI and APG of docs/differentiable.md, or a plugin's); tables label them. A
    name the registry does not know is not the paper's either."""
    from x8jax.agents import registry  # JAX only once a record is read
    try:
        return not registry.get(controller).in_paper
    except ValueError:
        return True


def ours_variant(controller: str, variant: str) -> bool:
    """Whether ``variant`` is one of ours (a memory variant, say): a variant the controller has
    that the paper's tables do not list. Names the registry does not know (the paper's own
    wind checkpoints, "turbulence" and "gusts") are not ours."""
    from x8jax.agents import registry  # JAX only once a record is read
    try:
        entry = registry.get(controller)
    except ValueError:
        return False
    return variant in entry.variants and variant not in entry.paper_table_variants


def paper_trained_on(record: dict) -> bool:
    """Whether a record's controller was built and trained as the paper did for the record's
    setting (not a variant of ours; no wind: trained on no wind; wind: on that wind's mix;
    designed controllers: always), so that it belongs in the paper's layouts; the robustness
    sweep trains memory variants and on other scenarios too."""
    if ours_variant(record["controller"], record.get("variant", "base")):
        return False
    train = record.get("train_scenario", "nominal")
    if record["scenario"] == "nominal":
        return train == "nominal"
    if record["scenario"] not in ("turbulence", "gusts"):
        return False
    return train == f"{record['scenario']}_mix" or (train == "nominal"
                                                      and record.get("train_seeds") is None)


def controller_label(controller: str) -> str:
    """The controller's name in a table, marked where the paper has no such controller."""
    return f"{controller} (beyond the paper)" if beyond_the_paper(controller) else controller


def paper_value(controller: str, variant: str, scenario: str, level: str, refs: str) -> dict:
    """The paper's figures for a record, or an empty dict where the paper has none."""
    if scenario == "nominal":
        row = NO_WIND.get((controller, variant), {}).get(refs)
        if row is None:
            return {}
        return {"paper_rmse": row[0], "paper_rmse_sem": row[1], "paper_fluct": row[2]}
    table = {"turbulence": TURBULENCE, "gusts": GUSTS}.get(scenario, {})
    levels = table.get(controller, {}).get(refs)
    if levels is None or WIND_VARIANT.get(controller) != variant:
        return {}
    out = {"paper_rmse": levels[LEVELS.index(level)]}
    if controller == "pid" and refs == "easy":
        out["paper_fluct"] = PID_FLUCT_EASY[scenario][LEVELS.index(level)]
    return out
