"""Trained policies saved with their config, to be evaluated again without retraining.

Format: a directory holding

* ``policy.json`` -- ``{"format": "x8jax-policy", "version": 1, "algorithm": <a name in
  `x8jax.agents.registry`>, "config": <the config as a dict>, "metadata": {...}}``;
* ``params.msgpack`` -- the policy parameters of every trained model (leading model axis), a
  nested dict of arrays written by `flax.serialization.msgpack_serialize`.

``load_policy(path)`` gives back the `Policy`, the parameter batch and the config, ready for
`x8jax.task.evaluate.evaluate_policy`.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import serialization

from x8jax.agents import registry
from x8jax.task.policies import Policy

FORMAT, VERSION = "x8jax-policy", 1


def config_to_dict(config) -> dict:
    """A config dataclass as JSON-able values (tuples as lists)."""
    if hasattr(config, "to_dict"):
        return config.to_dict()
    return {k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(config).items()}


def config_from_dict(config_type, data: dict):
    if hasattr(config_type, "from_dict"):
        return config_type.from_dict(data)
    return config_type(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


class SavedPolicy(NamedTuple):
    policy: Policy
    params: Any  # leading model axis
    config: Any
    metadata: dict


def save_policy(path: str, algorithm: str, config, params_batch, metadata: dict | None = None):
    """Write ``params_batch`` and ``config`` (and JSON-able ``metadata``) under ``path``."""
    registry.get(algorithm)  # an unknown name is an error that lists the known ones
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "params.msgpack"), "wb") as f:
        f.write(serialization.msgpack_serialize(as_lists(jax.device_get(params_batch))))
    header = {"format": FORMAT, "version": VERSION, "algorithm": algorithm,
              "config": config_to_dict(config), "metadata": metadata or {}}
    with open(os.path.join(path, "policy.json"), "w") as f:
        json.dump(header, f, indent=1)
    return path


def as_lists(tree):
    """Tuples inside nested dicts and lists as lists: msgpack stores lists but not tuples."""
    if isinstance(tree, dict):
        return {k: as_lists(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return [as_lists(v) for v in tree]
    return tree


def as_tuples(tree):
    """`as_lists` undone: the trainers build their sequences of layers as tuples (TD-MPC2's),
    never as lists, so a loaded policy gets the trained one's tree structure, and a program
    compiled for the trained parameters flies the loaded ones without compiling again."""
    if isinstance(tree, dict):
        return {k: as_tuples(v) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return tuple(as_tuples(v) for v in tree)
    return tree


def load_policy(path: str, changes: dict | None = None) -> SavedPolicy:
    """Read a directory written by `save_policy`; ``changes`` replace fields of its config
    (the policy is built from the changed config; the parameters stay as saved)."""
    header_path = os.path.join(path, "policy.json")
    if not os.path.exists(header_path):
        raise ValueError(f"{path!r} holds no saved policy (no policy.json)")
    way_out = (f"delete {path!r} to train it again (a sweep then retrains that run), or restore "
               "it from a copy")
    try:
        with open(header_path) as f:
            header = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{header_path} is unreadable ({error}); {way_out}") from error
    if not isinstance(header, dict) or header.get("format") != FORMAT or (
            header.get("version") != VERSION):
        raise ValueError(f"{header_path} is not an {FORMAT} v{VERSION} file")
    algorithm = registry.get(header["algorithm"])
    config = config_from_dict(algorithm.config_type, header["config"])
    if changes:
        config = config.replace(**changes)
    params_path = os.path.join(path, "params.msgpack")
    try:
        with open(params_path, "rb") as f:
            params = jax.tree.map(jnp.asarray,
                                  as_tuples(serialization.msgpack_restore(f.read())))
    except (OSError, ValueError) as error:
        raise ValueError(f"{params_path} is missing or unreadable ({error}); {way_out}") from error
    return SavedPolicy(algorithm.policy(config), params, config, header["metadata"])
