"""Training progress saved between the chunks of a host loop, so an interrupted run resumes.

`save_progress` writes every leaf of a pytree (a trainer's state, its metrics so far) and a JSON
position (the next iteration) to one ``.npz``, atomically, after each chunk; `load_progress` reads
it back into the structure of a freshly initialised state. Training is invariant to chunking
(its randomness lives in the state), so a resumed run ends with the same bits as one that was
never interrupted.
"""

from __future__ import annotations

import json
import os

import jax
import numpy as np


def save_progress(path: str, tree, position: dict) -> None:
    """Write every leaf of ``tree`` and the JSON-able ``position`` to ``path`` (.npz), atomically:
    a kill during the write leaves the previous file intact."""
    leaves = [np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))]
    arrays = {f"leaf_{i:05d}": x for i, x in enumerate(leaves)}
    arrays["position"] = np.frombuffer(json.dumps(position).encode(), np.uint8)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_progress(path: str, like):
    """``(tree, position)`` from `save_progress`, with ``like``'s structure; None if no file.

    Raises ValueError if the file's leaves do not match ``like`` (another run's progress)."""
    if not os.path.exists(path):
        return None
    leaves, treedef = jax.tree.flatten(like)
    with np.load(path) as data:
        names = sorted(k for k in data.files if k.startswith("leaf_"))
        if len(names) != len(leaves):
            raise ValueError(f"{path} holds {len(names)} arrays, this run needs {len(leaves)}: "
                             f"it is another run's progress; delete it to start over")
        loaded = []
        for i, (name, leaf) in enumerate(zip(names, leaves)):
            value = data[name]
            if value.shape != np.shape(leaf) or value.dtype != leaf.dtype:
                raise ValueError(f"{path}: array {i} is {value.dtype}{list(value.shape)}, this "
                                 f"run needs {leaf.dtype}{list(np.shape(leaf))}; "
                                 f"delete it to start over")
            loaded.append(value)
        position = json.loads(data["position"].tobytes().decode())
    return jax.tree.unflatten(treedef, loaded), position
