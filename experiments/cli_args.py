"""The command line's parsing helpers: comma lists, ``--import`` (controllers registered from
outside the package) and ``--set KEY=VALUE`` read as each config field's type."""

from __future__ import annotations

import ast
import dataclasses

from x8jax.agents import registry


def csv_list(text):
    return [t for t in text.split(",") if t] if text else None


def import_modules(modules) -> None:
    """``--import``: each module name or ``.py`` path imported before the algorithms are read,
    so the controllers it registers (`x8jax.agents.registry.register`) can be named in
    ``--algos``."""
    for where in modules or ():
        registry.import_plugin(where)


def parse_overrides(settings, runs, preset: str) -> dict:
    """``--set`` items as ``{algorithm: {field: value}}`` for the trained algorithms of ``runs``.

    ``KEY=VALUE`` sets the field of every algorithm that has it, ``ALGO.KEY=VALUE`` of ``ALGO``
    only; VALUE is read as the field's type (a number, bool (True/true, False/false), tuple or
    string). Every run's config is built with the result, so an unknown field or an
    inconsistent value is an error before any work (naming the fields there are)."""
    trained = {r.controller: registry.get(r.controller) for r in runs}
    trained = {name: entry for name, entry in trained.items() if entry.trained}
    overrides = {}
    for item in settings:
        key, sep, text = item.partition("=")
        algo, _, field = key.rpartition(".")
        if not sep or not field:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE or ALGO.KEY=VALUE")
        if algo and algo not in trained:
            raise ValueError(f"--set {item!r}: {algo!r} is not trained in this run; trained: "
                             f"{sorted(trained)}")
        fields = {name: config_fields(a.config(preset)) for name, a in trained.items()
                  if not algo or name == algo}
        targets = [name for name, known in fields.items() if field in known]
        if not targets:
            listed = "; ".join(f"{name}: {', '.join(sorted(known))}"
                               for name, known in fields.items())
            raise ValueError(f"--set {item!r}: unknown field {field!r}; the fields are "
                             + (listed or "none (nothing in this run is trained)"))
        for name in targets:
            overrides.setdefault(name, {})[field] = typed_value(item, fields[name][field], text)
    for name, changes in overrides.items():
        for variant in sorted({r.variant for r in runs if r.controller == name}):
            trained[name].config(preset, variant, **changes)
    return overrides


def config_fields(config) -> dict:
    """Every settable field of a config and its current value (hyperparameters included)."""
    fields = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    hyper = fields.pop("hyper", None)
    if hyper is not None:
        fields.update({f.name: getattr(hyper, f.name) for f in dataclasses.fields(hyper)})
    return fields


def typed_value(item: str, current, text: str):
    """``text`` as a value of ``current``'s type (a string field takes the text as it is, or
    a number, since some take either: TD-MPC2's ``discount`` is "heuristic" or a value; a field
    without a value, None, takes any Python literal)."""
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        value = text
    if isinstance(current, str):
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        return value if number else text
    if hasattr(current, "dtype") and getattr(current, "ndim", 1) == 0:
        current = current.item()  # a hyperparameter stored as a scalar array
    expected = next((kind for kind in (bool, int, float, tuple) if isinstance(current, kind)),
                    None)
    if expected is bool and text.strip().lower() in ("true", "false"):
        value = text.strip().lower() == "true"  # true/false as well as Python's True/False
    if expected is float and type(value) is int:
        value = float(value)
    if expected is tuple and isinstance(value, list):
        value = tuple(value)
    if expected is not None and type(value) is not expected:
        kind = {bool: "a bool (True or False)", int: "an int", float: "a float",
                tuple: "a tuple"}[expected]
        raise ValueError(f"--set {item!r}: the field takes {kind} (preset value {current!r})")
    return value
