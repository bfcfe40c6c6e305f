"""Read PyTorch ``.pt`` files (``torch.save``'s zip format) as numpy arrays, without torch.

A ``.pt`` file is a zip holding ``<name>/data.pkl``, a pickle of the saved object whose tensors
point, by persistent id ``("storage", storage type, key, location, numel)``, at raw little-endian
storages ``<name>/data/<key>``. Unpickling can run arbitrary code, so `TensorUnpickler` resolves
only the globals that rebuild tensors and ordered dicts, each to a small local function that
builds a numpy array, and refuses every other global with `pickle.UnpicklingError` before
anything is called. ``read_torch_file(path)`` gives the saved object with numpy arrays in place
of tensors (state dicts stay `collections.OrderedDict`).
"""

from __future__ import annotations

import collections
import io
import pickle
import zipfile
from typing import NamedTuple

import numpy as np


class StorageType(NamedTuple):
    """What a ``torch.<X>Storage`` global stands for here: its element type."""

    name: str
    dtype: np.dtype


# torch storage class -> numpy element type (little-endian, as torch writes them by default)
STORAGE_DTYPES = {"DoubleStorage": "<f8", "FloatStorage": "<f4", "HalfStorage": "<f2",
                  "LongStorage": "<i8", "IntStorage": "<i4", "ShortStorage": "<i2",
                  "CharStorage": "i1", "ByteStorage": "u1", "BoolStorage": "?"}


def rebuild_tensor(storage, storage_offset, size, stride, requires_grad=False,
                   backward_hooks=None, metadata=None):
    """``torch._utils._rebuild_tensor_v2``: a copy of the strided view of ``storage`` (a 1-D
    array) at ``storage_offset`` with ``size`` and ``stride`` in elements, bounds checked."""
    del requires_grad, backward_hooks, metadata
    if not isinstance(storage, np.ndarray) or storage.ndim != 1:
        raise pickle.UnpicklingError(f"a tensor's storage must come from a persistent id, got "
                                     f"{type(storage).__name__}")
    size, stride = tuple(int(n) for n in size), tuple(int(s) for s in stride)
    offset = int(storage_offset)
    if len(size) != len(stride) or offset < 0 or min(size + stride, default=0) < 0:
        raise pickle.UnpicklingError(f"bad tensor layout: offset {offset}, size {size}, "
                                     f"stride {stride}")
    if 0 in size:
        return np.zeros(size, storage.dtype)
    last = offset + sum((n - 1) * s for n, s in zip(size, stride))
    if last >= storage.size:
        raise pickle.UnpicklingError(f"tensor of size {size}, stride {stride} at offset "
                                     f"{offset} reads past its storage of {storage.size} "
                                     f"elements")
    view = np.lib.stride_tricks.as_strided(storage[offset:], size,
                                           tuple(s * storage.itemsize for s in stride),
                                           writeable=False)
    return np.array(view)


def rebuild_parameter(data, requires_grad=False, backward_hooks=None):
    """``torch._utils._rebuild_parameter``: a parameter is its data."""
    del requires_grad, backward_hooks
    return data


ALLOWED_GLOBALS = {("torch._utils", "_rebuild_tensor_v2"): rebuild_tensor,
                   ("torch._utils", "_rebuild_parameter"): rebuild_parameter,
                   ("collections", "OrderedDict"): collections.OrderedDict,
                   **{("torch", name): StorageType(name, np.dtype(dtype))
                      for name, dtype in STORAGE_DTYPES.items()}}


class TensorUnpickler(pickle.Unpickler):
    """Unpickles ``data.pkl`` of a ``.pt`` zip with only `ALLOWED_GLOBALS`; storages are read
    from ``archive`` under ``prefix/data/``."""

    def __init__(self, file, archive: zipfile.ZipFile, prefix: str):
        super().__init__(file)
        self.archive, self.prefix = archive, prefix
        self.storages = {}

    def find_class(self, module, name):
        if (module, name) not in ALLOWED_GLOBALS:
            raise pickle.UnpicklingError(
                f"refused global {module}.{name}: a checkpoint may only rebuild tensors and "
                f"ordered dicts ({', '.join(sorted(f'{m}.{n}' for m, n in ALLOWED_GLOBALS))})")
        return ALLOWED_GLOBALS[(module, name)]

    def persistent_load(self, pid):
        """``("storage", StorageType, key, location, numel)`` -> the storage as a 1-D array."""
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"
                and isinstance(pid[1], StorageType)):
            raise pickle.UnpicklingError(f"unsupported persistent id {pid!r}")
        _, storage_type, key, _, numel = pid
        if key not in self.storages:
            member = f"{self.prefix}/data/{key}"
            try:
                raw = self.archive.read(member)
            except KeyError:
                raise pickle.UnpicklingError(f"storage {member} is missing") from None
            array = np.frombuffer(raw, storage_type.dtype)
            if array.size < int(numel):
                raise pickle.UnpicklingError(f"storage {member} holds {array.size} elements, "
                                             f"its tensor header says {numel}")
            self.storages[key] = array[:int(numel)]
        return self.storages[key]


def read_torch_file(path) -> object:
    """The object ``torch.save`` wrote to ``path``, tensors as numpy arrays (copies)."""
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path} is not a zip: only torch.save's zip format (torch >= 1.6) is "
                         f"read, not the legacy format")
    with zipfile.ZipFile(path) as archive:
        pickles = [n for n in archive.namelist() if n.endswith("/data.pkl") and n.count("/") == 1]
        if len(pickles) != 1:
            raise ValueError(f"{path} should hold one <name>/data.pkl, found {pickles}")
        prefix = pickles[0][:-len("/data.pkl")]
        byteorder = (archive.read(f"{prefix}/byteorder").decode().strip()
                     if f"{prefix}/byteorder" in archive.namelist() else "little")
        if byteorder != "little":
            raise ValueError(f"{path} was written {byteorder}-endian; only little-endian "
                             f"storages are read")
        with io.BytesIO(archive.read(pickles[0])) as data:
            return TensorUnpickler(data, archive, prefix).load()
