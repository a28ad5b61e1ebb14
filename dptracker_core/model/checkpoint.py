"""Safe, strict loading of official DPTracker / OSTrack / AVTrack checkpoints.

Official ``.pth.tar`` files are ``{'net': state_dict, 'settings': <object>, ...}``
pickles. Nothing from the file is ever imported or called beyond an allow-list:

1. ``torch.load(weights_only=True)`` first (plain state dicts, our own files);
2. where that refuses a global, a restricted unpickler: allow-listed tensor
   rebuild functions and plain containers are resolved; any other class becomes
   an inert record of its pickled state, never imported. Building an instance
   the way plain objects pickle (``__new__`` + state) yields such a record;
   *calling* a non-allow-listed global, which is how pickle payloads run code,
   raises :class:`UnsafeCheckpointError` naming it, and so does a bare
   reference to such a global (a class or function stored as a value).
"""
from __future__ import annotations

import collections
import io
import os
import pickle
import types
import zipfile
from collections.abc import Mapping

import numpy as np
import torch


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be read: missing, truncated or not a checkpoint."""


class UnsafeCheckpointError(CheckpointError):
    """A checkpoint whose pickle would call code outside the allow-list."""


class CheckpointMismatchError(CheckpointError):
    """A readable checkpoint whose keys or shapes do not fit the model."""


def _allowed_globals() -> dict[str, object]:
    allowed: dict[str, object] = {
        "collections.OrderedDict": collections.OrderedDict,
        "torch._utils._rebuild_tensor": torch._utils._rebuild_tensor,
        "torch._utils._rebuild_tensor_v2": torch._utils._rebuild_tensor_v2,
        "torch._utils._rebuild_parameter": torch._utils._rebuild_parameter,
        "torch._utils._rebuild_parameter_with_state": torch._utils._rebuild_parameter_with_state,
        "torch.Size": torch.Size,
        "torch.device": torch.device,
        "_codecs.encode": __import__("codecs").encode,
        "builtins.set": set,
        "builtins.frozenset": frozenset,
        "builtins.complex": complex,
        "builtins.bytearray": bytearray,
        "builtins.slice": slice,
        "numpy.ndarray": np.ndarray,
        "numpy.dtype": np.dtype,
    }
    for prefix in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed[f"{prefix}._reconstruct"] = np._core.multiarray._reconstruct
        allowed[f"{prefix}.scalar"] = np._core.multiarray.scalar
    for name in dir(np.dtypes):
        if name.endswith("DType"):
            allowed[f"numpy.dtypes.{name}"] = getattr(np.dtypes, name)
    for dtype in vars(torch).values():
        if isinstance(dtype, torch.dtype):
            allowed[str(dtype)] = dtype
    return allowed


_ALLOWED = _allowed_globals()


class OpaqueObject:
    """Inert stand-in for an instance of a class that the checkpoint names.

    ``qualified_name`` says which class it stood for; ``state`` holds what the
    pickle stored for it (its ``__dict__``, items, or list elements).
    """

    qualified_name = "?"

    def __new__(cls, *args, **kwargs):
        instance = super().__new__(cls)
        instance.state = {}
        return instance

    def __init__(self, *args, **kwargs):
        raise UnsafeCheckpointError(
            f"checkpoint pickle calls {self.qualified_name}, which is not on the allow-list of "
            "tensor and container constructors; refusing to run code from the file")

    def __setstate__(self, state):
        self.state = state

    def __setitem__(self, key, value):
        self.state[key] = value

    def append(self, value):
        self.state.setdefault("items", []).append(value)

    def extend(self, values):
        self.state.setdefault("items", []).extend(values)


def _opaque_class(module: str, name: str) -> type:
    return type(name, (OpaqueObject,), {"qualified_name": f"{module}.{name}", "__module__": "opaque." + module})


class RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        qualified = f"{module}.{name}"
        if qualified in _ALLOWED:
            return _ALLOWED[qualified]
        return _opaque_class(module, name)


restricted_pickle = types.SimpleNamespace(
    __name__="dptracker_restricted_pickle",
    Unpickler=RestrictedUnpickler,
    load=lambda f, **kwargs: RestrictedUnpickler(f, **kwargs).load(),
)


def _refuse_bare_class_references(value: object) -> None:
    """Instances of foreign classes are kept as records; a foreign class or function itself is refused."""
    if isinstance(value, type) and issubclass(value, OpaqueObject):
        raise UnsafeCheckpointError(f"checkpoint references {value.qualified_name} itself, which is not on the "
                                    "allow-list; refusing it")
    children = value.state if isinstance(value, OpaqueObject) else value
    if isinstance(children, Mapping):
        children = [*children.keys(), *children.values()]
    if isinstance(children, (list, tuple, set, frozenset)):
        for child in children:
            _refuse_bare_class_references(child)


def read_checkpoint(path: str | os.PathLike) -> object:
    """Everything the file holds, with non-allow-listed objects as inert records."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        try:
            return torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError:
            checkpoint = torch.load(path, map_location="cpu", weights_only=False, pickle_module=restricted_pickle)
            _refuse_bare_class_references(checkpoint)
            return checkpoint
    except UnsafeCheckpointError as error:
        raise UnsafeCheckpointError(f"{path}: {error}") from None
    except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile,
            KeyError, IndexError, TypeError, AttributeError) as error:
        reason = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise CheckpointError(f"{path}: not a readable torch checkpoint (truncated or another format): "
                              f"{reason}") from None


def state_dict_of(checkpoint: object, path: str = "checkpoint") -> dict[str, torch.Tensor]:
    """The network weights: ``checkpoint['net']`` (official layout) or the dict itself."""
    weights = checkpoint.get("net", checkpoint) if isinstance(checkpoint, Mapping) else None
    if not isinstance(weights, Mapping) or not weights or not all(
            isinstance(v, torch.Tensor) for v in weights.values()):
        raise CheckpointError(f"{path}: holds no state dict (expected {{'net': state_dict}} or a state dict)")
    return dict(weights)


def save_checkpoint(path: str | os.PathLike, model: torch.nn.Module, **extra) -> None:
    """Write ``{'net': state_dict, **extra}`` atomically (official layout, no custom classes)."""
    path = os.fspath(path)
    buffer = io.BytesIO()
    torch.save({"net": model.state_dict(), **extra}, buffer)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        f.write(buffer.getbuffer())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
