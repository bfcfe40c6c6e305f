"""The registry: every controller a sweep can run, found one way, by its name.

Two kinds of entry share one lookup (`get`, `names`) and what the sweeps read of them (name,
``trained``, variants, ``config``, ``train_params``, ``policy``, ``seeds``):

* `Algorithm`, a learned one: its config type (with its presets), its variants (how each
  changes the config and the training environment), its trainer factory and the `Policy` its
  trained parameters fly (PPO, SAC, TD-MPC2, APG);
* `Designed`, a controller designed rather than trained: its config, its `Policy` and its
  parameters from (config, EnvParams it is designed on) (the paper's PID, registered here;
  beyond the paper, `x8jax.control.lqr` and `x8jax.control.oracle` register theirs).

Each entry's own module registers it (`register`, at the module's end), so adding a controller
means writing one file. How they are found: the built-in modules (`BUILTIN_MODULES`, by name,
imported on first use), then any installed package's entry points in the group
``x8jax.agents`` (`ENTRY_POINT_GROUP`: a module that registers on import, or an entry itself),
then whatever was imported (`import_plugin`, ``python -m experiments run --import MODULE``).
`register` checks that an algorithm has what a sweep needs (`presets.REQUIRED`). The presets
themselves and the paper's seeds are `x8jax.agents.presets`. `x8jax.agents.checkpoint`,
`experiments/` and the benchmarks read controllers only from here.

The config type provides ``preset(name, **overrides)``, ``replace(**changes)``, ``to_dict()``
and ``from_dict(d)`` (as `x8jax.agents.config.PresetConfig` does); the trainer factory
``make_trainer(config, env_params) -> trainer.Trainer``.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import importlib.util
import sys
from pathlib import Path
from typing import Any, Callable, Mapping

import jax.numpy as jnp

from x8jax.agents import presets
from x8jax.agents.presets import CAPS_WEIGHT, PAPER_SEEDS, model_seeds  # noqa: F401
from x8jax.task.env import EnvParams
from x8jax.task.policies import PID, PIDGains, Policy

# Every built-in controller and the module that registers it, in the order they are listed.
# Names, not imports: a module is imported when its controller is first asked for (the
# control layer's modules import this one, never the reverse).
BUILTIN_MODULES = {"pid": __name__, "lqr": "x8jax.control.lqr",
                   "mppi-oracle": "x8jax.control.oracle", "ppo": "x8jax.agents.ppo",
                   "sac": "x8jax.agents.sac", "tdmpc2": "x8jax.agents.tdmpc2",
                   "apg": "x8jax.agents.apg"}
ENTRY_POINT_GROUP = "x8jax.agents"


@dataclasses.dataclass(frozen=True)
class Variant:
    """How a variant changes an algorithm: config settings, and the training reward's clips
    (c_phi, c_theta, c_delta) when it trains on another reward (None: unchanged).
    ``preset_settings`` (preset name -> settings) go over ``settings`` under that preset only:
    where a preset of ours needs another setting for this variant (SAC's AVP under ``fast``)."""

    settings: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    reward_clips: tuple | None = None
    description: str = ""
    preset_settings: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)

    def settings_for(self, preset: str) -> dict:
        """The config settings of this variant under ``preset``."""
        return {**self.settings, **self.preset_settings.get(preset, {})}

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
    """A learned controller: its config type and presets, trainer factory, evaluation policy
    and variants. ``trained`` (and `Designed`'s) is a class constant, not a field."""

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
    trained = True

    def seeds(self, n: int) -> tuple:
        """The seed integers of ``n`` models trained together."""
        return model_seeds(n)

    def variant(self, name: str) -> Variant:
        if name not in self.variants:
            raise ValueError(f"unknown variant {name!r} for {self.name}; choose one of "
                             f"{sorted(self.variants)}")
        return self.variants[name]

    def config(self, preset: str, variant: str = "base", **overrides):
        """The ``preset`` config with ``variant``'s settings, then ``overrides``, applied."""
        return self.config_type.preset(preset, **{**self.variant(variant).settings_for(preset),
                                                  **overrides})

    def train_params(self, variant: str, env_params: EnvParams) -> EnvParams:
        """The training EnvParams of ``variant`` (AVP trains on its own reward clips)."""
        return self.variant(variant).train_params(env_params)

    @property
    def paper_table_variants(self) -> tuple:
        return tuple(self.variants) if self.table_variants is None else self.table_variants


@dataclasses.dataclass(frozen=True)
class Designed:
    """A controller designed rather than trained: its config (``config_type()``, the same for
    every preset), the `Policy` that flies it and its parameters from (config, EnvParams it is
    designed on). One variant, base; one "seed"."""

    name: str
    config_type: Callable[[], Any]
    policy: Callable[[Any], Policy]  # config -> Policy
    params: Callable[[Any, EnvParams], Any]  # (config, env_params) -> its parameters
    description: str = ""
    in_paper: bool = False
    trained = False
    variants = {"base": BASE}
    paper_table_variants = ("base",)
    wind_variant = "base"
    evaluation_extras = None

    def seeds(self, n: int) -> tuple:
        del n
        return (0,)

    def variant(self, name: str) -> Variant:
        if name != "base":
            raise ValueError(f"{self.name} has one variant, 'base', not {name!r}")
        return BASE

    def config(self, preset: str | None = None, variant: str = "base", **overrides):
        del preset  # designed once, whatever the budget
        self.variant(variant)
        return self.config_type(**overrides)

    def train_params(self, variant: str, env_params: EnvParams) -> EnvParams:
        self.variant(variant)
        return env_params


REGISTRY: dict[str, Algorithm | Designed] = {}
CONFIG_METHODS = ("preset", "replace", "to_dict", "from_dict")


def register(entry: Algorithm | Designed) -> Algorithm | Designed:
    """Add (or replace) ``entry`` under its name, after checking it; returns it. An
    `Algorithm` must have the presets of `presets.REQUIRED`, with every variant's settings
    valid on them (what a sweep of ``--preset tiny`` builds), and a config type with
    `CONFIG_METHODS`."""
    if not isinstance(entry, (Algorithm, Designed)):
        raise TypeError(f"register takes a registry.Algorithm or registry.Designed, got "
                        f"{type(entry).__name__}")
    if isinstance(entry, Algorithm):
        check_algorithm(entry)
    REGISTRY[entry.name] = entry
    return entry


def check_algorithm(algorithm: Algorithm) -> None:
    name, config_type = algorithm.name, algorithm.config_type
    if algorithm.wind_variant not in algorithm.variants:
        raise ValueError(f"{name}: wind_variant {algorithm.wind_variant!r} is not one "
                         f"of its variants {sorted(algorithm.variants)}")
    unknown = set(algorithm.paper_table_variants) - set(algorithm.variants)
    if unknown:
        raise ValueError(f"{name}: table_variants {sorted(unknown)} are not variants")
    missing = [m for m in CONFIG_METHODS if not callable(getattr(config_type, m, None))]
    if missing:
        raise ValueError(f"{name}: its config type {getattr(config_type, '__name__', config_type)}"
                         f" lacks {', '.join(missing)}; a sweep needs {', '.join(CONFIG_METHODS)}"
                         f" (subclass x8jax.agents.config.PresetConfig)")
    known = getattr(config_type, "PRESETS", None)
    for preset in presets.REQUIRED:
        if known is not None and preset not in known:
            raise ValueError(
                f"{name}: its config {config_type.__name__} has no preset {preset!r} (it has "
                f"{sorted(known)}); every algorithm needs the presets {list(presets.REQUIRED)}: "
                f"the smoke run a sweep of `--preset {preset}` trains. Add "
                f"PRESETS[{preset!r}] to {config_type.__name__} (the sweep presets are "
                f"{', '.join(presets.PRESETS)})")
        for variant in algorithm.variants:
            try:
                algorithm.config(preset, variant)
            except (ValueError, TypeError) as error:
                raise ValueError(f"{name}: variant {variant!r} on preset {preset!r}, which a "
                                 f"sweep of `--preset {preset}` builds, fails: {error}") from error


_discovered = False


def discover() -> None:
    """Import the entry points of `ENTRY_POINT_GROUP` (once): each names a module that
    registers its controllers on import, or an `Algorithm` / `Designed`, registered here."""
    global _discovered
    if _discovered:
        return
    _discovered = True
    for point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            loaded = point.load()
        except Exception as error:
            raise ValueError(f"entry point {point.name} = {point.value!r} of group "
                             f"{ENTRY_POINT_GROUP!r} failed to import: {error}") from error
        if isinstance(loaded, (Algorithm, Designed)):
            register(loaded)


def import_plugin(where: str):
    """Import a module by name or a ``.py`` file by path (``--import``), so the controllers it
    registers can be named; a file already imported from the same path is not run again."""
    if where.endswith(".py"):
        path = Path(where).resolve()
        if not path.is_file():
            raise ValueError(f"--import {where!r}: no such file")
        name = path.stem
        module = sys.modules.get(name)
        if module is not None:
            if Path(getattr(module, "__file__", None) or "").resolve() == path:
                return module
            raise ValueError(f"--import {where!r}: a module named {name!r} is imported already "
                             f"(from {getattr(module, '__file__', None) or 'built-in'}); rename "
                             f"the file")
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # before running it: dataclasses look their module up
        spec.loader.exec_module(module)
        return module
    try:
        return importlib.import_module(where)
    except ImportError as error:
        raise ValueError(f"--import {where!r}: cannot import it ({error}); give an importable "
                         f"module or a path ending in .py") from error


def names() -> tuple:
    """Every controller: the built-in ones first, then any registered later."""
    discover()
    return tuple(BUILTIN_MODULES) + tuple(n for n in REGISTRY if n not in BUILTIN_MODULES)


def paper_names() -> tuple:
    """The controllers the paper flew: what the sweeps run unless ``--algos`` says otherwise."""
    return tuple(name for name in names() if get(name).in_paper)


def get(name: str) -> Algorithm | Designed:
    """The controller called ``name`` (a built-in one is imported on first use)."""
    if name not in REGISTRY and name in BUILTIN_MODULES:
        importlib.import_module(BUILTIN_MODULES[name])
    if name not in REGISTRY:
        discover()
    if name not in REGISTRY:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(names())} (one "
                         f"from outside x8jax: --import its module or .py file, or install "
                         f"it with an {ENTRY_POINT_GROUP!r} entry point)")
    return REGISTRY[name]


register(Designed("pid", PIDGains, lambda config: PID, lambda config, env_params: config,
                  "the paper's PID (Table 1)", in_paper=True))
