"""The agent registry: everything the rest of the project needs to know about an algorithm.

An `Algorithm` names its config type (with its presets), its variants (how each changes the
config and the training environment), its trainer factory and the `Policy` its trained
parameters fly. Each algorithm's own module registers it (`register`, at the module's end), so
adding an algorithm means writing one file; the built-in modules are imported on first use.
`x8jax.agents.checkpoint`, `experiments/` and the benchmarks read algorithms only from here.

The config type provides ``preset(name, **overrides)``, ``replace(**changes)``, ``to_dict()``
and ``from_dict(d)`` (as `x8jax.agents.config.PresetConfig` does); the trainer factory
``make_trainer(config, env_params) -> trainer.Trainer``.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable, Mapping

import jax.numpy as jnp

from x8jax.task.env import EnvParams
from x8jax.task.policies import Policy

# The paper's seeds name the first five models' PRNG keys (another framework's random streams
# cannot be matched); further models get 10000 + i.
PAPER_SEEDS = (1, 2164, 2989, 4508, 6930)
BUILTIN_MODULES = {"ppo": "x8jax.agents.ppo", "sac": "x8jax.agents.sac",
                   "tdmpc2": "x8jax.agents.tdmpc2"}
CAPS_WEIGHT = 0.05  # the paper's CAPS temporal weight lambda_T, for every algorithm


@dataclasses.dataclass(frozen=True)
class Variant:
    """How a variant changes an algorithm: config settings, and the training reward's clips
    (c_phi, c_theta, c_delta) when it trains on another reward (None: unchanged)."""

    settings: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    reward_clips: tuple | None = None
    description: str = ""

    def train_params(self, env_params: EnvParams) -> EnvParams:
        if self.reward_clips is None:
            return env_params
        return env_params.replace(
            reward_clips=jnp.asarray(self.reward_clips, env_params.reward_clips.dtype))


BASE = Variant(description="the paper's base reward")


def caps(setting: str) -> Variant:
    """CAPS (Mysore et al. 2021): the algorithm's temporal-smoothness weight ``setting`` (a
    config or hyperparameter name) at the paper's `CAPS_WEIGHT`."""
    return Variant(settings={setting: CAPS_WEIGHT},
                   description=f"CAPS temporal smoothness term, {setting} = {CAPS_WEIGHT}")


def avp(clips: tuple) -> Variant:
    """The action-variation penalty: training on the AVP reward with the agent's ``clips``."""
    return Variant(reward_clips=tuple(clips), description=f"AVP reward, clips {tuple(clips)}")


def paper_variants(caps_setting: str, avp_clips: tuple) -> dict:
    """The paper's three variants of an agent: base, CAPS on ``caps_setting`` and AVP with the
    agent's ``avp_clips``."""
    return {"base": BASE, "caps": caps(caps_setting), "avp": avp(avp_clips)}


def memory_variants(variants: Mapping[str, Variant], memories: Mapping[str, str],
                    setting: str = "memory") -> dict:
    """Ours: each of ``variants`` again per memory kind, ``setting`` = ``memories[prefix]``,
    named ``prefix`` (for base) or ``prefix-variant`` ("gru", "gru-caps", ...)."""
    return {(prefix if name == "base" else f"{prefix}-{name}"): dataclasses.replace(
                variant, settings={**variant.settings, setting: memory},
                description=f"ours: {memory} memory; {variant.description}")
            for prefix, memory in memories.items() for name, variant in variants.items()}


@dataclasses.dataclass(frozen=True)
class Algorithm:
    name: str
    config_type: type
    make_trainer: Callable  # (config, env_params) -> trainer.Trainer
    policy: Callable[[Any], Policy]  # config -> the Policy that flies the trained parameters
    variants: Mapping[str, Variant] = dataclasses.field(default_factory=lambda: {"base": BASE})
    # The variants the paper's Table 6 lists (default: every variant) and the one it trained
    # on the wind mixes (Figures 4 and 5).
    table_variants: tuple | None = None
    wind_variant: str = "base"
    # (config, params_batch) -> extra numbers recorded beside its evaluations (or None).
    evaluation_extras: Callable | None = None
    description: str = ""
    in_paper: bool = True  # False: beyond the paper, swept only where asked for by name

    def variant(self, name: str) -> Variant:
        if name not in self.variants:
            raise ValueError(f"unknown variant {name!r} for {self.name}; choose one of "
                             f"{sorted(self.variants)}")
        return self.variants[name]

    def config(self, preset: str, variant: str = "base", **overrides):
        """The ``preset`` config with ``variant``'s settings, then ``overrides``, applied."""
        return self.config_type.preset(preset, **{**self.variant(variant).settings,
                                                  **overrides})

    def train_params(self, variant: str, env_params: EnvParams) -> EnvParams:
        """The training EnvParams of ``variant`` (AVP trains on its own reward clips)."""
        return self.variant(variant).train_params(env_params)

    @property
    def paper_table_variants(self) -> tuple:
        return tuple(self.variants) if self.table_variants is None else self.table_variants


REGISTRY: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    """Add (or replace) ``algorithm`` under its name; returns it."""
    if algorithm.wind_variant not in algorithm.variants:
        raise ValueError(f"{algorithm.name}: wind_variant {algorithm.wind_variant!r} is not one "
                         f"of its variants {sorted(algorithm.variants)}")
    unknown = set(algorithm.paper_table_variants) - set(algorithm.variants)
    if unknown:
        raise ValueError(f"{algorithm.name}: table_variants {sorted(unknown)} are not variants")
    REGISTRY[algorithm.name] = algorithm
    return algorithm


def names() -> tuple:
    """Every algorithm: the built-in ones first, then any registered later."""
    return tuple(BUILTIN_MODULES) + tuple(n for n in REGISTRY if n not in BUILTIN_MODULES)


def get(name: str) -> Algorithm:
    """The algorithm called ``name`` (a built-in one is imported on first use)."""
    if name not in REGISTRY and name in BUILTIN_MODULES:
        importlib.import_module(BUILTIN_MODULES[name])
    if name not in REGISTRY:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(names())}")
    return REGISTRY[name]


def model_seeds(n: int) -> tuple:
    """The seed integers of ``n`` models trained together (their PRNG keys' seeds)."""
    return tuple(PAPER_SEEDS[i] if i < len(PAPER_SEEDS) else 10_000 + i for i in range(n))
