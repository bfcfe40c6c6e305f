"""The allowed range of every numeric field of every agent config, in one table.

`check_ranges` runs on every config `config.PresetConfig.replace` builds (presets, variants and
``--set`` overrides alike), after the config's own `validate` (which checks how fields fit
together), so a value no training can use (a negative learning rate, a zero batch, a discount
above 1) is refused before anything compiles, with the field, the value and the range:
``ppo.learning_rate=-1.0 is out of range: must be > 0``.

A field's rule is the first of `RULES` whose pattern matches ``ALGO.FIELD`` (`fnmatch`): the
named exceptions first, then the generic rules (sizes and counts are integers >= 1, learning
rates > 0, discounts and lambdas in [0, 1], coefficients >= 0). Booleans and strings are not
numbers here; a tuple of sizes (``hidden``) is checked entry by entry; a hyperparameter given
as an array (one value per model) is checked in every entry.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import math
import numbers

import jax
import numpy as np


@dataclasses.dataclass(frozen=True)
class Rule:
    """Values in [low, high] (either end open where ``*_open``; None: unbounded), integers
    only where ``integer``; always finite."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def allows(self, value) -> bool:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        if self.integer and not isinstance(value, numbers.Integral):
            return False
        value = float(value)
        return math.isfinite(value) and (
            self.low is None or value > self.low or (value == self.low and not self.low_open)
        ) and (self.high is None or value < self.high or (value == self.high
                                                          and not self.high_open))

    def describe(self) -> str:
        kind = "an integer " if self.integer else ""
        if self.low is not None and self.high is not None:
            return (f"must be {kind}in {'(' if self.low_open else '['}{self.low:g}, "
                    f"{self.high:g}{')' if self.high_open else ']'}")
        if self.low is not None:
            return f"must be {kind}{'>' if self.low_open else '>='} {self.low:g}"
        return "must be a finite number"


COUNT = Rule(low=1, integer=True)
COUNT_OR_ZERO = Rule(low=0, integer=True)
POSITIVE = Rule(low=0, low_open=True)
NON_NEGATIVE = Rule(low=0)
UNIT = Rule(low=0, high=1)
FINITE = Rule()

# First match wins: named fields, then the generic rules by name.
RULES = (
    ("tdmpc2.num_q", Rule(low=2, integer=True)),  # two heads are drawn for the target
    ("tdmpc2.num_bins", Rule(low=2, integer=True)),
    ("*num_pi_trajs", COUNT_OR_ZERO),
    ("*.q_dropout", Rule(low=0, high=1, high_open=True)),
    ("*.tau", Rule(low=0, high=1, low_open=True)),  # Polyak rates
    ("*.rho", Rule(low=0, high=1, low_open=True)),
    ("*.discount", Rule(low=0, high=1, low_open=True)),  # when a number, not a name
    ("*.edge_targets", UNIT),  # a fraction of episodes, not a count of targets
    ("*.gae_lambda", UNIT),
    ("*.td_lambda", UNIT),
    ("*.clip_coef", POSITIVE),
    ("*.temperature", NON_NEGATIVE),  # 0: every elite weighs the same
    ("*.enc_lr_scale", POSITIVE),
    ("*.initial_alpha", POSITIVE),
    ("*.target_entropy", FINITE),
    ("*.vmin", FINITE),
    ("*.vmax", FINITE),
    ("*.log_std_m??", FINITE),  # log_std_min, log_std_max
    # Generic: learning rates, clipping norms and stds; discounts; weights; sizes and counts.
    ("*learning_rate", POSITIVE),
    ("*lr", POSITIVE),
    ("*_norm", POSITIVE),  # max_grad_norm, grad_clip_norm
    ("*_std", POSITIVE),  # min_std, max_std, eval_max_std
    ("*.gamma", UNIT),
    ("*_lambda", NON_NEGATIVE),  # caps_lambda
    ("*_coef", NON_NEGATIVE),
    ("*num_*", COUNT),
    ("*_size", COUNT),
    ("*_dim", COUNT),
    ("*steps*", COUNT),  # num_steps, total_timesteps, steps_per_iteration, ...
    ("*_per_step", COUNT),
    ("*iterations", COUNT),
    ("*_every", COUNT),
    ("*_targets", COUNT),
    ("*_epochs", COUNT),
    ("*_frequency", COUNT),
    ("*_length", COUNT),
    ("*_updates", COUNT),
    ("*_repeat", COUNT),
    ("*hidden", COUNT),  # every layer's width
    ("*.horizon", COUNT),
    ("*.learning_starts", COUNT),
    ("*.n_step", COUNT),
)


def rule_for(algorithm: str, field: str) -> Rule | None:
    """The rule of ``algorithm``'s ``field``, None if no pattern matches it."""
    name = f"{algorithm}.{field}"
    return next((rule for pattern, rule in RULES if fnmatch.fnmatchcase(name, pattern)), None)


def algorithm_name(config) -> str:
    """``PPOConfig`` -> ``ppo``: the prefix a field is named with in errors and ``--set``."""
    return type(config).__name__.removesuffix("Config").lower()


def numeric_fields(config) -> dict:
    """Every numeric field of ``config`` and its hyperparameters (numbers, arrays of numbers
    and tuples of them; booleans and strings left out), by name."""
    fields = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    hyper = fields.pop("hyper", None)
    if hyper is not None:
        fields.update({f.name: getattr(hyper, f.name) for f in dataclasses.fields(hyper)})
    return {name: value for name, value in fields.items() if _is_numeric(value)}


def _is_numeric(value) -> bool:
    if isinstance(value, tuple):
        return bool(value) and all(_is_numeric(v) for v in value)
    if isinstance(value, (bool, str)) or value is None:
        return False
    return isinstance(value, numbers.Real) or hasattr(value, "dtype")


def _values(value) -> list:
    """The numbers a field holds: itself, a tuple's entries or an array's (as Python numbers);
    [] for a traced array, whose values are not known here."""
    if isinstance(value, tuple):
        return [v for entry in value for v in _values(entry)]
    if isinstance(value, jax.core.Tracer):
        return []
    if hasattr(value, "dtype"):
        return np.asarray(value).ravel().tolist()
    return [value]


def declared_floats(config) -> set:
    """The fields of ``config`` and its hyperparameters whose declared default is a float: a
    name that reads like a count there (an outside algorithm's ``step_size``) is no count, only
    positive."""
    classes = [config] + ([config.hyper] if hasattr(config, "hyper") else [])
    return {f.name for c in classes for f in dataclasses.fields(c)
            if isinstance(f.default, float)}


def check_ranges(config) -> None:
    """Raise ValueError naming the first numeric field of ``config`` outside its rule's range
    (fields without a rule are left to the config's own `validate`)."""
    algorithm, floats = algorithm_name(config), declared_floats(config)
    for field, value in numeric_fields(config).items():
        rule = rule_for(algorithm, field)
        if rule is None:
            continue
        if rule.integer and field in floats:
            rule = POSITIVE
        bad = next((v for v in _values(value) if not rule.allows(v)), None)
        if bad is not None:
            shown = value if isinstance(value, (tuple, numbers.Real)) else bad
            raise ValueError(f"{algorithm}.{field}={shown!r} is out of range: "
                             f"{rule.describe()}")
