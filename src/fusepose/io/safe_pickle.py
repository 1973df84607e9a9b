"""Numpy ``.npy`` / ``.npz`` files that hold pickles, read without running arbitrary code.

Dataset preprocessing scripts often ``np.save`` a dict (the learnable-triangulation Human3.6M
labels) or ``np.savez`` nested dicts (VideoPose3D's ``data_3d_h36m.npz``): such members are
object arrays whose payload is a pickle, and ``np.load(..., allow_pickle=True)`` would execute
whatever that pickle names. :func:`load_npy` / :func:`load_npz` parse the numpy header
themselves and unpickle object payloads with :class:`RestrictedUnpickler`, which admits only
numpy arrays, dtypes and scalars (under both ``numpy.core`` and ``numpy._core``: files written by
numpy 1 and 2) and plain containers; any other global is refused with :class:`UnsafePickleError`
naming the file and the offending ``module.name``. Plain (non-object) members are read by numpy
with ``allow_pickle=False``.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from os import PathLike
from pathlib import Path
from typing import IO, Any

import numpy as np

from fusepose.io.errors import FormatError

__all__ = ["UnsafePickleError", "RestrictedUnpickler", "load_npy", "load_npz", "safe_loads"]


class UnsafePickleError(FormatError):
    """A pickle names a global outside the admitted numpy and container types."""


def _numpy_core():
    try:
        from numpy import _core as core  # numpy >= 2
    except ImportError:  # pragma: no cover - numpy 1
        from numpy import core  # type: ignore[no-redef]
    return core


def _allowed() -> dict[tuple[str, str], Any]:
    core = _numpy_core()
    multiarray = core.multiarray
    table: dict[tuple[str, str], Any] = {
        ("numpy", "ndarray"): np.ndarray,
        ("numpy", "dtype"): np.dtype,
        ("collections", "OrderedDict"): __import__("collections").OrderedDict,
        ("builtins", "set"): set,
        ("builtins", "frozenset"): frozenset,
        ("builtins", "bytearray"): bytearray,
        ("builtins", "complex"): complex,
    }
    for prefix in ("numpy.core", "numpy._core"):
        table[(f"{prefix}.multiarray", "_reconstruct")] = multiarray._reconstruct
        table[(f"{prefix}.multiarray", "scalar")] = multiarray.scalar
        table[(f"{prefix}.numeric", "_frombuffer")] = core.numeric._frombuffer
    # Python 2-style bytes in protocol 2 pickles: ``_codecs.encode(text, "latin1")`` only.
    table[("_codecs", "encode")] = _latin1_encode
    # Numpy scalar types by name (``numpy.float64`` ...), used by dtype reconstruction.
    for name in (
        "bool_",
        "int8",
        "int16",
        "int32",
        "int64",
        "uint8",
        "uint16",
        "uint32",
        "uint64",
        "float16",
        "float32",
        "float64",
        "complex64",
        "complex128",
        "str_",
        "bytes_",
        "void",
        "object_",
    ):
        table[("numpy", name)] = getattr(np, name)
    return table


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    if encoding not in ("latin1", "latin-1"):
        raise pickle.UnpicklingError(f"_codecs.encode with encoding {encoding!r} is not admitted")
    return text.encode("latin1")


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the globals of :func:`_allowed`.

    Args:
        file: a binary file positioned at the pickle.
        source: the file's name, for messages.
    """

    _ALLOWED: dict[tuple[str, str], Any] | None = None

    def __init__(self, file: IO[bytes], source: str = "<pickle>") -> None:
        super().__init__(file, encoding="latin1")
        self.source = source
        if RestrictedUnpickler._ALLOWED is None:
            RestrictedUnpickler._ALLOWED = _allowed()

    def find_class(self, module: str, name: str) -> Any:
        allowed = RestrictedUnpickler._ALLOWED or {}
        if (module, name) in allowed:
            return allowed[(module, name)]
        raise UnsafePickleError(
            f"{self.source}: the pickle refers to {module}.{name}, which is not a numpy array, "
            "dtype, scalar or plain container; refusing to load it (it could run code)"
        )

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(f"{self.source}: persistent ids are not admitted")


def safe_loads(data: bytes, source: str = "<pickle>") -> Any:
    """Unpickle ``data`` with :class:`RestrictedUnpickler`."""
    return _unpickle(io.BytesIO(data), source)


def _unpickle(f: IO[bytes], source: str) -> Any:
    try:
        return RestrictedUnpickler(f, source).load()
    except UnsafePickleError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as err:
        raise FormatError(f"{source}: not a readable numpy pickle ({err})") from None
    except (MemoryError, OverflowError, RecursionError, IndexError, KeyError) as err:
        what = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        raise FormatError(f"{source}: a damaged pickle ({what})") from None


def _read_member(f: IO[bytes], source: str) -> Any:
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
    except ValueError as err:
        raise FormatError(f"{source}: not a .npy file ({err})") from None
    if not dtype.hasobject:
        f.seek(0)
        try:
            return np.lib.format.read_array(f, allow_pickle=False)
        except ValueError as err:
            raise FormatError(f"{source}: truncated or malformed array ({err})") from None
    value = _unpickle(f, source)
    if isinstance(value, np.ndarray) and value.shape != tuple(shape):
        raise FormatError(f"{source}: header says shape {shape}, the pickle holds {value.shape}")
    return value


def _unwrap(value: Any) -> Any:
    """A 0-d object array (``np.save`` of a dict) -> the object it holds."""
    if isinstance(value, np.ndarray) and value.dtype == object and value.shape == ():
        return value.item()
    return value


def load_npy(path: str | PathLike[str]) -> Any:
    """Read a ``.npy`` file; object payloads through the restricted unpickler.

    Returns the array, or the object a 0-d object array holds (a dict saved by ``np.save``).

    Raises:
        UnsafePickleError: the pickle names a global outside numpy arrays, dtypes, scalars and
            plain containers.
        FormatError: not a ``.npy`` file, or truncated.
    """
    path = Path(path)
    with path.open("rb") as f:
        return _unwrap(_read_member(f, str(path)))


def load_npz(path: str | PathLike[str]) -> dict[str, Any]:
    """Read every member of a ``.npz`` archive (see :func:`load_npy`): ``{name: value}``."""
    path = Path(path)
    out: dict[str, Any] = {}
    try:
        archive = zipfile.ZipFile(path)
    except zipfile.BadZipFile as err:
        raise FormatError(f"{path}: not a .npz archive ({err})") from None
    with archive:
        for member in archive.namelist():
            name = member[:-4] if member.endswith(".npy") else member
            with archive.open(member) as raw:
                buf = io.BytesIO(raw.read())  # seekable, as numpy's header reader needs
            out[name] = _unwrap(_read_member(buf, f"{path}[{member}]"))
    return out
