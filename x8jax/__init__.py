"""x8jax: the Skywalker X8 attitude-control benchmark of Olivares et al. (ICINCO 2024) in JAX."""

from x8jax import threefry  # noqa: F401  (first: the CPU lowering of every hash below)
from x8jax.env import AttitudeEnv, EnvParams, EnvState, WindDistribution
from x8jax.evaluate import evaluate_policy, make_evaluate, rollout, rollout_targets
from x8jax.params import X8Params, x8_params
from x8jax.policies import PID, PIDGains, Policy
from x8jax.scenarios import AIRFRAME_SCENARIOS, SCENARIOS, fixed_target, make_params
from x8jax.targets import REFERENCE_SETS, targets_deg, targets_rad
from x8jax.wind import LEVELS

__all__ = [
    "AttitudeEnv", "EnvParams", "EnvState", "WindDistribution", "evaluate_policy",
    "make_evaluate", "rollout", "rollout_targets", "X8Params", "x8_params", "PID", "PIDGains",
    "Policy", "SCENARIOS", "AIRFRAME_SCENARIOS", "fixed_target", "make_params", "REFERENCE_SETS",
    "targets_deg", "targets_rad", "LEVELS",
]
