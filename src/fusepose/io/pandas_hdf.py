"""pandas' HDF5 tables (``DataFrame.to_hdf``) read through h5py, without pandas or PyTables and
without running the pickles they hold.

DeepLabCut writes its predictions with ``DataFrame.to_hdf``. PyTables keeps a frame's numbers as
plain HDF5 datasets, but a ``format="table"`` frame's column names as pickled Python lists in
attributes, which pandas unpickles as they come: a crafted file runs code there. Here those
attributes go through :class:`fusepose.io.safe_pickle.RestrictedUnpickler` (plain containers,
strings and numbers only; anything else is refused naming the file), and everything else is read
as datasets. Written by hand because no kept library reads these files without pandas.

The two layouts pandas writes:

- ``format="table"`` (DeepLabCut's ``analyze_videos``): the frame's group has the attribute
  ``info`` (``{1: {"names": [level names]}}``) and ``values_cols`` (the value blocks); its
  ``table`` dataset is a compound of ``index`` and ``values_block_N`` fields, each block's
  columns pickled in the dataset's ``values_block_N_kind`` attribute.
- ``format="fixed"`` (labelled data; ``to_hdf``'s default): ``block{b}_values`` (rows, items)
  with its ``block{b}_items`` (or, for a MultiIndex, ``_level{i}`` and ``_label{i}`` arrays), and
  the index ``axis1`` stored alike.

Only what a frame of numbers needs is read: value blocks of other types (pickled objects) are
refused with a :class:`~fusepose.io.errors.FormatError` naming the block.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

from fusepose.io.errors import FormatError
from fusepose.io.safe_pickle import safe_loads

__all__ = ["HdfFrame", "frame_keys", "h5py_available", "read_hdf_frame"]

#: What reading these files needs, for the message when it is missing.
INSTALL = "pip install h5py (or 'fusepose[deeplabcut]')"

Label = str | int | float


@dataclass(frozen=True)
class HdfFrame:
    """One pandas frame of numbers.

    Attributes:
        level_names: the column index's level names (``None`` where unnamed).
        columns: ``(C,)`` each column's labels, one per level.
        index: ``(R,)`` each row's index labels (one per index level).
        values: ``(R, C)`` float64.
    """

    level_names: tuple[str | None, ...]
    columns: tuple[tuple[Label, ...], ...]
    index: tuple[tuple[Label, ...], ...]
    values: np.ndarray


def _h5py() -> Any:
    try:
        import h5py
    except ModuleNotFoundError:
        return None
    return h5py


def h5py_available() -> bool:
    """Whether h5py, which this reader needs, is installed."""
    return _h5py() is not None


@contextmanager
def _reading(path: Path) -> Iterator[Any]:
    """The open file; what h5py raises on a damaged file made one :class:`FormatError`."""
    h5py = _h5py()
    if h5py is None:
        raise FormatError(f"{path}: reading pandas' HDF5 files needs h5py ({INSTALL})")
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    try:
        with h5py.File(path, "r") as f:
            yield f
    except FormatError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError, TypeError, IndexError) as e:
        detail = " ".join(str(e).split()) or type(e).__name__
        raise FormatError(f"{path}: not a readable HDF5 file ({detail})") from None


def _frames(f: Any) -> list[str]:
    """The groups of ``f`` that hold a pandas object (``/name``), in the file's order."""
    h5py = _h5py()
    out: list[str] = []

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Group) and "pandas_type" in obj.attrs:
            out.append("/" + name)

    f.visititems(visit)
    return out


def frame_keys(path: str | PathLike[str]) -> list[str]:
    """The keys (``/df_with_missing``...) of the pandas objects in the file at ``path``."""
    path = Path(path)
    with _reading(path) as f:
        return _frames(f)


def _text(value: Any) -> str:
    return value.decode("utf-8") if isinstance(value, bytes | np.bytes_) else str(value)


def _pickled(attrs: Any, name: str, where: str) -> Any:
    """A pickled attribute of PyTables, through the restricted unpickler (``None`` if absent)."""
    if name not in attrs:
        return None
    raw = attrs[name]
    if isinstance(raw, np.ndarray):
        raw = raw.tobytes()
    if not isinstance(raw, bytes | np.bytes_):
        return raw  # stored as a plain HDF5 value
    return safe_loads(bytes(raw), f"{where} attribute {name!r}")


def _label(value: Any) -> Label:
    if isinstance(value, bytes | np.bytes_):
        return value.decode("utf-8")
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _labels(value: Any) -> tuple[Label, ...]:
    return tuple(_label(v) for v in value) if isinstance(value, tuple | list) else (_label(value),)


def _number_block(data: Any, where: str) -> np.ndarray:
    array = np.asarray(data)
    if array.dtype.kind not in "fiub":
        raise FormatError(f"{where}: holds {array.dtype} values, not numbers")
    return array.astype(np.float64)


def _read_table(g: Any, where: str) -> HdfFrame:
    info = _pickled(g.attrs, "info", where) or {}
    level = info.get(1, {}) if isinstance(info, dict) else {}
    blocks = _pickled(g.attrs, "values_cols", where) or []
    index_cols = _pickled(g.attrs, "index_cols", where) or [(0, "index")]
    if "table" not in g:
        raise FormatError(f"{where}: a pandas table without its 'table' dataset")
    table = g["table"]
    rows = table[()]
    fields = rows.dtype.names or ()
    columns: list[tuple[Label, ...]] = []
    values: list[np.ndarray] = []
    for block in blocks:
        name = _text(block)
        if name not in fields:
            raise FormatError(f"{where}/table: no field {name!r} of its values_cols")
        items = _pickled(table.attrs, f"{name}_kind", f"{where}/table") or []
        block_values = _number_block(rows[name], f"{where}/table field {name!r}")
        block_values = block_values.reshape(len(rows), -1)
        if block_values.shape[1] != len(items):
            raise FormatError(
                f"{where}/table: field {name!r} has {block_values.shape[1]} columns, "
                f"its {name}_kind names {len(items)}"
            )
        columns.extend(_labels(item) for item in items)
        values.append(block_values)
    index_fields = [_text(pair[1]) for pair in index_cols]
    for name in index_fields:
        if name not in fields:
            raise FormatError(f"{where}/table: no index field {name!r}")
    index = tuple(tuple(_label(row[name]) for name in index_fields) for row in rows)
    names = tuple(level.get("names", [None] * (len(columns[0]) if columns else 1)))
    matrix = np.concatenate(values, axis=1) if values else np.zeros((len(rows), 0))
    return HdfFrame(names, tuple(columns), index, matrix)


def _fixed_axis(g: Any, prefix: str, where: str) -> tuple[list[tuple[Label, ...]], list[Any]]:
    """A fixed frame's axis (``axis1``, ``block0_items``): its labels and level names."""
    variety = _text(g.attrs.get(f"{prefix}_variety", b"regular"))
    if variety == "regular":
        if prefix not in g:
            raise FormatError(f"{where}: no {prefix!r} dataset")
        data = g[prefix]
        name = _text(data.attrs.get("name", b"N."))
        return [(_label(v),) for v in data[()]], [None if name == "N." else name]
    if variety != "multi":
        raise FormatError(f"{where}: {prefix} of variety {variety!r}, not regular or multi")
    levels, names = [], []
    for i in range(int(g.attrs.get(f"{prefix}_nlevels", 0))):
        level, label = f"{prefix}_level{i}", f"{prefix}_label{i}"
        if level not in g or label not in g:
            raise FormatError(f"{where}: no {level!r} or {label!r} dataset")
        values = [_label(v) for v in g[level][()]]
        codes = g[label][()]
        if len(codes) and (codes.max() >= len(values) or codes.min() < -1):
            raise FormatError(f"{where}/{label}: codes outside its {len(values)} levels")
        levels.append(["" if c < 0 else values[c] for c in codes])
        name = _text(g[level].attrs.get("name", b"N."))
        names.append(None if name == "N." else name)
    return list(zip(*levels, strict=True)), names


def _read_fixed(g: Any, where: str) -> HdfFrame:
    index, _ = _fixed_axis(g, "axis1", where)
    columns: list[tuple[Label, ...]] = []
    values: list[np.ndarray] = []
    names: list[Any] = []
    for b in range(int(g.attrs.get("nblocks", 0))):
        items, names = _fixed_axis(g, f"block{b}_items", where)
        if f"block{b}_values" not in g:
            raise FormatError(f"{where}: no 'block{b}_values' dataset")
        block = _number_block(g[f"block{b}_values"][()], f"{where}/block{b}_values")
        if block.shape == (len(items), len(index)) and block.shape != (len(index), len(items)):
            block = block.T
        if block.shape != (len(index), len(items)):
            raise FormatError(
                f"{where}/block{b}_values: shape {block.shape}, its axes say "
                f"{(len(index), len(items))}"
            )
        columns.extend(items)
        values.append(block)
    matrix = np.concatenate(values, axis=1) if values else np.zeros((len(index), 0))
    return HdfFrame(tuple(names) or (None,), tuple(columns), tuple(index), matrix)


def read_hdf_frame(path: str | PathLike[str], key: str) -> HdfFrame:
    """The pandas frame ``key`` (``/df_with_missing``) of the HDF5 file at ``path``.

    Raises:
        FormatError: no such file, not HDF5, no frame ``key``, or a layout this reader does not
            know (naming the group and the attribute or dataset).
        UnsafePickleError: a pickled attribute names anything but plain containers.
    """
    path = Path(path)
    with _reading(path) as f:
        where = f"{path}:{key}"
        if key not in f:
            raise FormatError(f"{path}: no pandas object {key!r}")
        g = f[key]
        kind = _text(g.attrs.get("pandas_type", b""))
        if kind == "frame_table":
            return _read_table(g, where)
        if kind == "frame":
            return _read_fixed(g, where)
        raise FormatError(f"{where}: a pandas {kind or 'object'!r}, not a frame")
