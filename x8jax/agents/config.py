"""The preset machinery every agent's config shares: `PresetConfig` (named presets, checked
``replace``, JSON round trip) and `check_positive`."""

from __future__ import annotations

import dataclasses

import numpy as np

from x8jax.agents.ranges import check_ranges


ADDED_LATER = "added_later"


def added_later(default):
    """A config field added after runs that did not use it were published: at ``default`` it
    is left out of ``to_dict``, hence out of the sweeps' config ids (`Setup.fingerprint`), so
    an option nobody sets leaves every earlier run's id, records and saved policy valid. Set
    to anything else it is written as every field is, and makes a new run."""
    return dataclasses.field(default=default, metadata={ADDED_LATER: True})


class PresetConfig:
    """Mixin for frozen config dataclasses, optionally with a ``hyper`` field (the vmappable
    values).

    ``Config.preset(name, **overrides)``: the class's ``PRESETS[name]`` settings, then
    ``overrides``; names of ``hyper`` fields go into ``hyper``. ``replace`` checks the names,
    calls `validate` (how the fields fit together), then `ranges.check_ranges` (each numeric
    field's range). ``to_dict`` / ``from_dict`` round-trip through JSON (saved with
    checkpoints).
    """

    PRESETS: dict = {}

    @classmethod
    def preset(cls, name: str = "paper", **overrides):
        if name not in cls.PRESETS:
            raise ValueError(f"unknown preset {name!r} for {cls.__name__}; choose one of "
                             f"{sorted(cls.PRESETS)}")
        return cls().replace(**{**cls.PRESETS[name], **overrides})

    @classmethod
    def _has_hyper(cls) -> bool:
        return any(f.name == "hyper" for f in dataclasses.fields(cls))

    def replace(self, **changes):
        fields = {f.name for f in dataclasses.fields(self)}
        hyper_fields = ({f.name for f in dataclasses.fields(self.hyper)} if self._has_hyper()
                        else set())
        unknown = set(changes) - fields - hyper_fields
        if unknown:
            known = f"known: {sorted(fields - {'hyper'})}"
            if hyper_fields:
                known += f", hyperparameters {sorted(hyper_fields)}"
            raise ValueError(f"unknown {type(self).__name__} settings {sorted(unknown)}; {known}")
        if hyper_fields:
            hyper_changes = {k: changes.pop(k) for k in list(changes) if k in hyper_fields}
            changes["hyper"] = changes.pop("hyper", self.hyper).replace(**hyper_changes)
        config = dataclasses.replace(self, **changes)
        config.validate()
        check_ranges(config)
        return config

    def validate(self) -> None:
        """Raise ValueError on inconsistent settings (subclasses check their own)."""

    def to_dict(self) -> dict:
        """Every field, but those added after published runs (`added_later`) at their
        default, so that those runs keep their config ids; `from_dict` gives them back."""
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.metadata.get(ADDED_LATER) and value == f.default:
                continue
            if f.name == "hyper":
                value = {h.name: np.asarray(getattr(value, h.name)).tolist()
                         for h in dataclasses.fields(value)}
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, data: dict):
        data = dict(data)
        hyper = {"hyper": type(cls().hyper)(**data.pop("hyper", {}))} if cls._has_hyper() else {}
        data = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**hyper, **data)


def check_positive(config, *names) -> None:
    for name in names:
        value = getattr(config, name)
        if not (isinstance(value, int) and value >= 1):
            raise ValueError(f"{type(config).__name__}.{name} must be a positive integer, "
                             f"got {value!r}")
