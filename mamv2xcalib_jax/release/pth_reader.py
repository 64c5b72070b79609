"""Reading PyTorch checkpoint files without torch, and without running code from them.

``torch.save`` writes a pickle whose tensors are ``torch._utils._rebuild_tensor_v2(storage,
offset, size, stride, ...)`` calls over "persistent" storages kept outside the pickle: in the zip
format (torch >= 1.6) each storage is the file ``<archive>/data/<key>``; in the legacy format the
raw storages follow the pickle in the same file. A pickle can name any importable callable, so an
ordinary ``pickle.load`` of an untrusted checkpoint runs whatever the file asks for. Here the
unpickler's ``find_class`` resolves a short allow-list of names to *this module's own* stand-ins
(no torch attribute is ever imported or called) and raises :class:`UnsafeCheckpointError`, naming
the global, for anything else. Tensors come back as NumPy arrays built from the storage bytes
with their dtype, shape, strides and storage offset; tensors sharing one storage read the same
bytes, and every returned array is a contiguous copy (no array aliases another).
"""

from __future__ import annotations

import collections
import dataclasses
import io
import pickle
import pickletools
import struct
import tarfile
import zipfile
from pathlib import Path
from typing import Any, BinaryIO

import ml_dtypes
import numpy as np

# torch's storage classes -> element dtype. The names are what torch.save writes for tensors of
# each dtype (typed storages), both in the zip and the legacy format.
_STORAGE_DTYPES = {
    "DoubleStorage": np.dtype(np.float64),
    "FloatStorage": np.dtype(np.float32),
    "HalfStorage": np.dtype(np.float16),
    "BFloat16Storage": np.dtype(ml_dtypes.bfloat16),
    "LongStorage": np.dtype(np.int64),
    "IntStorage": np.dtype(np.int32),
    "ShortStorage": np.dtype(np.int16),
    "CharStorage": np.dtype(np.int8),
    "ByteStorage": np.dtype(np.uint8),
    "BoolStorage": np.dtype(np.bool_),
    "UntypedStorage": np.dtype(np.uint8),
}

# The legacy format's first pickle: torch.serialization's MAGIC_NUMBER, then its protocol version.
_LEGACY_MAGIC = 0x1950A86A20F9469CFC6C
_LEGACY_PROTOCOL = 1001


class UnsafeCheckpointError(pickle.UnpicklingError):
    """The file's pickle names a global outside the allow-list (it could run code); nothing was called."""


class CheckpointFormatError(ValueError):
    """The file is not a PyTorch checkpoint this reader understands, or it is malformed."""


@dataclasses.dataclass(frozen=True)
class _StorageType:
    """Stand-in for ``torch.<Name>Storage`` in a pickle: only its element dtype."""

    name: str

    @property
    def dtype(self) -> np.dtype:
        return _STORAGE_DTYPES[self.name]


@dataclasses.dataclass(frozen=True)
class _Storage:
    """One storage's elements, a 1-D array (shared by every tensor that views it)."""

    elements: np.ndarray


@dataclasses.dataclass(frozen=True)
class _TypeMarker:
    """Stand-in for a class a pickle names only as data (torch.Tensor, torch.nn.Parameter)."""

    name: str


def _tensor_from_storage(storage: Any, storage_offset: Any, size: Any, stride: Any) -> np.ndarray:
    """A contiguous copy of the strided view ``storage[offset + sum(i_k * stride_k)]``, checked in bounds."""
    if not isinstance(storage, _Storage):
        raise CheckpointFormatError(f"a tensor's storage is {type(storage).__name__}, not a checkpoint storage")
    try:
        offset = int(storage_offset)
        shape = tuple(int(s) for s in size)
        strides = tuple(int(s) for s in stride)
    except (TypeError, ValueError):
        raise CheckpointFormatError(
            f"malformed tensor record: offset {storage_offset!r}, size {size!r}, stride {stride!r}") from None
    if len(shape) != len(strides) or offset < 0 or min(shape + strides, default=0) < 0:
        raise CheckpointFormatError(f"malformed tensor record: offset {offset}, size {shape}, stride {strides}")
    elements = storage.elements
    if 0 in shape:
        return np.zeros(shape, elements.dtype)
    last = offset + sum((n - 1) * s for n, s in zip(shape, strides))
    if last >= elements.size:
        raise CheckpointFormatError(
            f"tensor of size {shape}, stride {strides}, offset {offset} reads element {last} of a storage "
            f"of {elements.size}")
    view = np.lib.stride_tricks.as_strided(
        elements[offset:], shape, tuple(s * elements.itemsize for s in strides), writeable=False)
    return np.array(view, order="C")


def _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad=False, backward_hooks=None,
                       metadata=None):
    """Stand-in for ``torch._utils._rebuild_tensor_v2``: the tensor as a NumPy array."""
    del requires_grad, backward_hooks, metadata
    return _tensor_from_storage(storage, storage_offset, size, stride)


def _rebuild_parameter(data, requires_grad=False, backward_hooks=None, state=None):
    """Stand-in for ``torch._utils._rebuild_parameter(_with_state)``: a parameter is its data."""
    del requires_grad, backward_hooks, state
    if not isinstance(data, np.ndarray):
        raise CheckpointFormatError(f"a parameter's data is {type(data).__name__}, not a tensor")
    return data


def _rebuild_from_type_v2(func, new_type, args, state):
    """Stand-in for ``torch._utils._rebuild_from_type_v2`` (tensor subclasses): the plain tensor."""
    del new_type, state
    if func not in (_rebuild_tensor_v2, _rebuild_parameter):
        raise UnsafeCheckpointError(f"_rebuild_from_type_v2 with a rebuild function {func!r} is not allowed")
    return func(*args)


def _numpy_dtype(name, align=False, copy=False):
    """Stand-in for ``numpy.dtype`` (numpy scalars in checkpoints): numeric and bool dtypes only."""
    del align, copy
    dtype = np.dtype(name if isinstance(name, str) else str(name))
    if dtype.kind not in "biuf":
        raise UnsafeCheckpointError(f"numpy dtype {dtype} is not allowed (only numeric and bool)")
    return dtype


def _numpy_scalar(dtype, data=None):
    """Stand-in for ``numpy.core.multiarray.scalar``: a numeric scalar from its bytes."""
    if not isinstance(dtype, np.dtype) or dtype.kind not in "biuf" or not isinstance(data, bytes):
        raise UnsafeCheckpointError("numpy scalar of a non-numeric dtype is not allowed")
    if len(data) != dtype.itemsize:
        raise CheckpointFormatError(f"numpy scalar of {dtype} with {len(data)} bytes")
    return np.frombuffer(data, dtype)[0]


def _allowed_globals() -> dict[tuple[str, str], Any]:
    allowed: dict[tuple[str, str], Any] = {
        ("collections", "OrderedDict"): collections.OrderedDict,
        ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
        ("torch._utils", "_rebuild_parameter"): _rebuild_parameter,
        ("torch._utils", "_rebuild_parameter_with_state"): _rebuild_parameter,
        ("torch._utils", "_rebuild_from_type_v2"): _rebuild_from_type_v2,
        ("torch", "Tensor"): _TypeMarker("torch.Tensor"),
        ("torch.nn.parameter", "Parameter"): _TypeMarker("torch.nn.Parameter"),
        ("numpy", "dtype"): _numpy_dtype,
        ("numpy.core.multiarray", "scalar"): _numpy_scalar,
        ("numpy._core.multiarray", "scalar"): _numpy_scalar,
    }
    for name in _STORAGE_DTYPES:
        allowed[("torch", name)] = _StorageType(name)
    return allowed


_ALLOWED = _allowed_globals()
ALLOWED_GLOBALS = tuple(sorted(f"{module}.{name}" for module, name in _ALLOWED))


_REBUILDS = {("torch._utils", name) for name in (
    "_rebuild_tensor_v2", "_rebuild_parameter", "_rebuild_parameter_with_state", "_rebuild_from_type_v2")}


def _skip_rebuild(*args):
    """Rebuild stand-in of a first pass that only collects storage records."""
    del args


class _RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that resolves only ``_ALLOWED`` and loads storages through ``load_storage``.

    With ``rebuild=False`` tensors come back as None (a pass that only collects storage records).
    """

    def __init__(self, file: BinaryIO, load_storage, rebuild: bool = True):
        super().__init__(file)
        self._load_storage = load_storage
        self._rebuild = rebuild

    def find_class(self, module: str, name: str) -> Any:
        if not self._rebuild and (module, name) in _REBUILDS:
            return _skip_rebuild
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise UnsafeCheckpointError(
                f"refusing to load the global {module}.{name}: it is not one of the tensor-rebuild and "
                f"container globals a checkpoint may name (ALLOWED_GLOBALS); nothing from the file was run"
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        if not isinstance(pid, tuple) or not pid or pid[0] != "storage":
            kind = pid[0] if isinstance(pid, tuple) and pid else pid
            raise UnsafeCheckpointError(f"refusing a persistent record of kind {kind!r} (only storages are read)")
        if len(pid) < 5 or not isinstance(pid[1], _StorageType):
            raise CheckpointFormatError(f"malformed storage record {pid!r}")
        _, storage_type, key, _location, numel = pid[:5]
        storage = self._load_storage(str(key), storage_type.dtype, int(numel))
        view_metadata = pid[5] if len(pid) > 5 else None
        if view_metadata is not None:  # legacy storage views: (view key, offset, size)
            _view_key, view_offset, view_size = view_metadata
            storage = _Storage(storage.elements[int(view_offset): int(view_offset) + int(view_size)])
        return storage


def _storage_from_bytes(raw: bytes, dtype: np.dtype, numel: int, big_endian: bool, what: str) -> _Storage:
    needed = numel * dtype.itemsize
    if len(raw) < needed:
        raise CheckpointFormatError(f"{what} holds {len(raw)} bytes, its record needs {needed}")
    elements = np.frombuffer(raw, dtype.newbyteorder(">" if big_endian else "<"), count=numel)
    return _Storage(elements.astype(dtype, copy=False) if big_endian else elements)


def _read_zip(archive: zipfile.ZipFile) -> Any:
    pickles = [name for name in archive.namelist() if name.endswith("/data.pkl") and name.count("/") == 1]
    if len(pickles) != 1:
        raise CheckpointFormatError(
            f"a torch zip checkpoint has exactly one <archive>/data.pkl; found {pickles or 'none'}")
    prefix = pickles[0][: -len("data.pkl")]
    names = set(archive.namelist())
    big_endian = f"{prefix}byteorder" in names and archive.read(f"{prefix}byteorder").strip() == b"big"
    cache: dict[str, _Storage] = {}

    def load_storage(key: str, dtype: np.dtype, numel: int) -> _Storage:
        if key not in cache:  # tensors sharing a storage share its key
            record = f"{prefix}data/{key}"
            if record not in names:
                raise CheckpointFormatError(f"storage {key!r} is missing from the archive ({record})")
            cache[key] = _storage_from_bytes(archive.read(record), dtype, numel, big_endian, record)
        return cache[key]

    with archive.open(pickles[0]) as stream:
        return _RestrictedUnpickler(io.BytesIO(stream.read()), load_storage).load()


def _read_legacy(stream: BinaryIO) -> Any:
    """torch < 1.6's format: magic, protocol, sys_info pickles, the object, the storage keys, the raw storages."""
    def header() -> Any:
        return _RestrictedUnpickler(stream, _no_storage).load()

    if header() != _LEGACY_MAGIC:
        raise CheckpointFormatError("not a PyTorch checkpoint (neither a zip archive nor the legacy magic number)")
    if header() != _LEGACY_PROTOCOL:
        raise CheckpointFormatError("unsupported legacy PyTorch protocol version")
    sys_info = header()
    big_endian = isinstance(sys_info, dict) and sys_info.get("little_endian") is False
    records: dict[str, tuple[np.dtype, int]] = {}

    def note_storage(key: str, dtype: np.dtype, numel: int) -> _Storage:
        # The bytes follow the pickle (in an order and with element sizes only the pickle gives),
        # so a first pass collects each storage's dtype and size and a second rebuilds the tensors.
        records.setdefault(key, (dtype, numel))
        return _Storage(np.zeros(0, dtype))

    main_pickle = _pickle_bytes(stream)
    _RestrictedUnpickler(io.BytesIO(main_pickle), note_storage, rebuild=False).load()
    keys = _RestrictedUnpickler(stream, _no_storage).load()
    if not isinstance(keys, list) or set(keys) != set(records):
        raise CheckpointFormatError("the legacy checkpoint's storage key list does not match its tensors")
    storages: dict[str, _Storage] = {}
    order = "<" if not big_endian else ">"
    for key in keys:
        dtype, numel = records[key]
        (count,) = struct.unpack(order + "q", stream.read(8))
        if count != numel:
            raise CheckpointFormatError(f"legacy storage {key!r} has {count} elements, its record says {numel}")
        storages[key] = _storage_from_bytes(stream.read(count * dtype.itemsize), dtype, count, big_endian,
                                            f"legacy storage {key!r}")
    return _RestrictedUnpickler(io.BytesIO(main_pickle), lambda key, dtype, numel: storages[key]).load()


def _no_storage(key: str, dtype: np.dtype, numel: int) -> _Storage:
    raise CheckpointFormatError(f"unexpected storage {key!r} in a legacy header pickle")


def _pickle_bytes(stream: BinaryIO) -> bytes:
    """The bytes of the next pickle in ``stream`` (up to and including its STOP), without unpickling it."""
    start = stream.tell()
    end = None
    for opcode, _arg, position in pickletools.genops(stream):
        if opcode.name == "STOP":
            end = position + 1
            break
    if end is None:
        raise CheckpointFormatError("truncated pickle in a legacy checkpoint")
    stream.seek(start)
    data = stream.read(end - start)
    stream.seek(end)
    return data


def load_pickled(path: str | Path) -> Any:
    """The object a ``torch.save`` file holds, with every tensor as a NumPy array.

    Containers come back as dicts / OrderedDicts / lists / tuples, tensors (and parameters) as
    contiguous arrays of their dtype (bfloat16 as ``ml_dtypes.bfloat16``), numpy scalars as numpy
    scalars. Raises :class:`UnsafeCheckpointError` (naming the global) before anything not on the
    allow-list could run, and :class:`CheckpointFormatError` for other files; the legacy (pre-1.6,
    non-zip) format is read too, the pre-0.4 tar format is not.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint file {path}")
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            return _read_zip(archive)
    if tarfile.is_tarfile(path):
        raise CheckpointFormatError(
            f"{path} is a tar archive: the pre-0.4 PyTorch tar format is not supported (re-save it with "
            f"torch.save in a current PyTorch)")
    with path.open("rb") as stream:
        try:
            return _read_legacy(stream)
        except UnsafeCheckpointError:
            raise
        except (pickle.UnpicklingError, EOFError, struct.error, ValueError, IndexError) as error:
            if isinstance(error, CheckpointFormatError):
                raise CheckpointFormatError(f"{path}: {error}") from None
            raise CheckpointFormatError(f"{path} is neither a torch zip checkpoint nor a legacy one: {error}") from None


@dataclasses.dataclass(frozen=True)
class TorchCheckpoint:
    """A checkpoint file's tensors and the rest.

    state_dict: ``{key: array}`` in the file's order (the ``state_dict`` entry of a training
      checkpoint, or the whole file when it is a bare state dict).
    extras: the other top-level entries (``config``, ``epoch``, ``optimizer`` with its tensors as
      arrays, losses, ...); empty for a bare state dict.
    legacy_format: whether the file was in the pre-1.6 non-zip format.
    """

    state_dict: dict[str, np.ndarray]
    extras: dict[str, Any]
    legacy_format: bool


def _is_state_dict(value: Any) -> bool:
    return isinstance(value, dict) and bool(value) and all(
        isinstance(k, str) and isinstance(v, np.ndarray) for k, v in value.items())


def read_checkpoint(path: str | Path) -> TorchCheckpoint:
    """Read a ``torch.save`` file: a training checkpoint (a dict with ``state_dict``) or a bare state dict.

    Returns a :class:`TorchCheckpoint`; raises :class:`CheckpointFormatError` when the file holds
    neither (naming what it does hold), and whatever :func:`load_pickled` raises.
    """
    obj = load_pickled(path)
    legacy = not zipfile.is_zipfile(path)
    if isinstance(obj, dict) and _is_state_dict(obj.get("state_dict")):
        extras = {k: v for k, v in obj.items() if k != "state_dict"}
        return TorchCheckpoint(dict(obj["state_dict"]), extras, legacy)
    if _is_state_dict(obj):
        return TorchCheckpoint(dict(obj), {}, legacy)
    what = f"a dict with keys {sorted(map(str, obj))}" if isinstance(obj, dict) else type(obj).__name__
    raise CheckpointFormatError(f"{path} holds {what}, neither a state dict nor a dict with a 'state_dict' entry")
