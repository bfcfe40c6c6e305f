"""x8jax: the Skywalker X8 attitude-control benchmark of Olivares et al. (ICINCO 2024) in JAX.

Layers, each importing only those before it: `sim` (the aircraft and its air), `task` (the
environment, scenarios, targets, evaluation, `Policy`), `agents` (the learners and their
registry), `control` (model-based controllers: LQR, the oracle MPPI), `visual` (recording,
frames, FlightGear) and `interop` (Gymnasium, gymnax, the paper's checkpoints).
"""

from x8jax.sim import threefry  # noqa: F401  (first: the CPU lowering of every hash below)
from x8jax.sim.params import X8Params, x8_params
from x8jax.sim.wind import LEVELS
from x8jax.task.env import AttitudeEnv, EnvParams, EnvState, WindDistribution
from x8jax.task.evaluate import evaluate_policy, make_evaluate, rollout, rollout_targets
from x8jax.task.policies import PID, PIDGains, Policy
from x8jax.task.scenarios import AIRFRAME_SCENARIOS, SCENARIOS, fixed_target, make_params
from x8jax.task.targets import REFERENCE_SETS, targets_deg, targets_rad

__all__ = [
    "AttitudeEnv", "EnvParams", "EnvState", "WindDistribution", "evaluate_policy",
    "make_evaluate", "rollout", "rollout_targets", "X8Params", "x8_params", "PID", "PIDGains",
    "Policy", "SCENARIOS", "AIRFRAME_SCENARIOS", "fixed_target", "make_params", "REFERENCE_SETS",
    "targets_deg", "targets_rad", "LEVELS",
]
