"""State files that hold data only: reading one can never run code.

sb3_vds's own state is JSON (:func:`to_json_data` / :func:`from_json_data`: numpy arrays, tensors and tuples
tagged by type) or tensors read with ``torch.load(weights_only=True)`` (:func:`load_tensors`). Files that
sb3_vds < 0.6 wrote with pickle are read through an allow-list of data types (:func:`load_legacy_pickle`), never
with a plain ``pickle.load``. SB3's own formats (a model zip's ``data``, ``save_replay_buffer``'s pickle) are
SB3's: as its docs say, load those only from sources you trust.
"""

from __future__ import annotations

import base64
import importlib
import io
import pickle
from typing import IO, Any

import numpy as np
import torch as th

_NDARRAY, _TENSOR, _TUPLE = "__ndarray__", "__tensor__", "__tuple__"


def to_json_data(value: Any) -> Any:
    """``value`` with its numpy arrays, numpy scalars, tensors and tuples turned into tagged JSON objects.

    :param value: nested dicts (string keys), lists, tuples, numbers, strings, arrays and tensors
    :return: what ``json.dump`` writes and :func:`from_json_data` reads back exactly
    """
    if isinstance(value, dict):
        if not all(isinstance(key, str) for key in value):
            raise TypeError(f"to_json_data: dict keys must be strings, got {sorted(map(repr, value))[:3]}")
        return {key: to_json_data(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        items = [to_json_data(item) for item in value]
        return {_TUPLE: items} if isinstance(value, tuple) else items
    if isinstance(value, th.Tensor):
        return {_TENSOR: _array_data(value.detach().cpu().numpy())}
    if isinstance(value, np.ndarray):
        return {_NDARRAY: _array_data(value)}
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"to_json_data: cannot store a {type(value).__name__} as data")


def from_json_data(value: Any) -> Any:
    """The value :func:`to_json_data` stored (arrays, tensors and tuples rebuilt from their tags).

    :param value: parsed JSON
    :return: the value
    """
    if isinstance(value, dict):
        if len(value) == 1 and next(iter(value)) in (_NDARRAY, _TENSOR, _TUPLE):
            tag, data = next(iter(value.items()))
            if tag == _TUPLE:
                return tuple(from_json_data(item) for item in data)
            array = _array_from_data(data)
            return th.from_numpy(array.copy()) if tag == _TENSOR else array
        return {key: from_json_data(item) for key, item in value.items()}
    if isinstance(value, list):
        return [from_json_data(item) for item in value]
    return value


def _array_data(array: np.ndarray) -> dict[str, Any]:
    if array.dtype.hasobject:
        raise TypeError("to_json_data: cannot store an array of Python objects as data")
    contiguous = np.ascontiguousarray(array)
    return {
        "dtype": contiguous.dtype.str,
        "shape": list(contiguous.shape),
        "data": base64.b64encode(contiguous.tobytes()).decode(),
    }


def _array_from_data(data: dict[str, Any]) -> np.ndarray:
    dtype = np.dtype(data["dtype"])
    if dtype.hasobject:
        raise ValueError("an array of Python objects is not data")
    return np.frombuffer(base64.b64decode(data["data"]), dtype=dtype).reshape(data["shape"])


# Reading old pickles: only the types that numpy arrays, numpy scalars and tensors are rebuilt from --------------


def _load_storage(data: bytes) -> Any:
    # torch's own loader of a pickled tensor's storage reads it with weights_only=False: read only tensors here.
    return th.load(io.BytesIO(data), weights_only=True)


_ALLOWED = {
    **{(module, "_reconstruct"): None for module in ("numpy.core.multiarray", "numpy._core.multiarray")},
    **{(module, "scalar"): None for module in ("numpy.core.multiarray", "numpy._core.multiarray")},
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("torch._utils", "_rebuild_tensor_v2"): None,
    ("torch.storage", "_load_from_bytes"): _load_storage,
    ("collections", "OrderedDict"): None,
}


class _DataUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in _ALLOWED:
            raise pickle.UnpicklingError(f"{module}.{name} is not a data type (the pickle would run it)")
        replacement = _ALLOWED[(module, name)]
        return replacement if replacement is not None else super().find_class(module, name)


def load_legacy_pickle(file: IO[bytes]) -> Any:
    """A pickle written by sb3_vds < 0.6 (random streams: dicts, tuples, numpy arrays, tensors), read through an
    allow-list: anything else (a class or function the pickle would call) raises ``pickle.UnpicklingError``.

    :param file: the open file
    :return: the value
    """
    return _DataUnpickler(file).load()


def load_tensors(data: bytes) -> Any:
    """What ``torch.save`` wrote, read with ``weights_only=True`` (tensors, containers, numbers, strings), numpy
    arrays and scalars allowed (sb3_vds < 0.6 saved MEGA's goals as arrays).

    :param data: the saved bytes
    :return: the value
    """
    try:
        multiarray: Any = importlib.import_module("numpy._core.multiarray")  # numpy >= 2
    except ImportError:  # pragma: no cover (numpy 1.x)
        multiarray = importlib.import_module("numpy.core.multiarray")
    allowed: list[Any] = [multiarray._reconstruct, multiarray.scalar, np.ndarray, np.dtype, *_dtype_classes()]
    with th.serialization.safe_globals(allowed):
        return th.load(io.BytesIO(data), weights_only=True)


def _dtype_classes() -> list[type]:
    dtypes = getattr(np, "dtypes", None)  # numpy >= 1.25
    names = [] if dtypes is None else [name for name in dir(dtypes) if name.endswith("DType") and name != "ObjectDType"]
    return [getattr(dtypes, name) for name in names]
