"""DeepLabCut's ``.h5`` predictions (pandas tables, written here by pandas and PyTables, read by
h5py alone): read as the CSV DeepLabCut writes of the same table; their pickles never run; without
h5py, the error says what to install or export."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from fusepose.capture.sources import read_views
from fusepose.io.deeplabcut import read_deeplabcut_csv
from fusepose.io.errors import FormatError
from fusepose.io.safe_pickle import UnsafePickleError

pd = pytest.importorskip("pandas")
pytest.importorskip("tables")


def _table(individuals: list[str] | None, index) -> pd.DataFrame:
    """DeepLabCut's layout: columns (scorer, [individuals,] bodyparts, coords)."""
    parts, coords = ["nose", "left_knee"], ["x", "y", "likelihood"]
    if individuals is None:
        columns = pd.MultiIndex.from_product(
            [["DLC_resnet50"], parts, coords], names=["scorer", "bodyparts", "coords"]
        )
    else:
        columns = pd.MultiIndex.from_product(
            [["DLC_resnet50"], individuals, parts, coords],
            names=["scorer", "individuals", "bodyparts", "coords"],
        )
    values = np.arange(len(index) * len(columns), dtype=float).reshape(len(index), -1) + 0.5
    values[1, :3] = np.nan  # the first body part of the first individual lost in frame 1
    return pd.DataFrame(values, columns=columns, index=index)


LABELLED = pd.MultiIndex.from_tuples([("labeled-data", "v1", f"img00{i}.png") for i in (4, 5, 6)])


@pytest.mark.parametrize(
    "individuals, index, layout",
    [
        (None, pd.RangeIndex(3), "table"),  # analyze_videos, one animal
        (["ind1", "ind2"], pd.RangeIndex(3), "table"),  # multi-animal
        (None, LABELLED, "fixed"),  # labelled data: image paths as the index
    ],
)
def test_h5_reads_as_its_csv(tmp_path: Path, individuals, index, layout) -> None:
    table = _table(individuals, index)
    h5, csv = tmp_path / "camA_DLC_resnet50.h5", tmp_path / "camA_DLC_resnet50.csv"
    table.to_hdf(h5, key="df_with_missing", format=layout, mode="w")  # as DeepLabCut writes it
    table.to_csv(csv)
    got, want = read_deeplabcut_csv(h5), read_deeplabcut_csv(csv)
    assert got.frames == want.frames and got.keypoints == want.keypoints == ("nose", "left_knee")
    assert len(got.people) == 3
    for a, b in zip(got.people, want.people, strict=True):
        assert a.shape == b.shape and bool((a == b).all())
    assert got.people[0][0, 1, 0] == 3.5  # frame 0, first individual's left knee x
    assert got.people[1][0, 0, 2] == 0.0  # the lost nose: missing
    assert read_views([h5])[0].frames == want.frames  # through --format auto


def test_h5_that_is_not_deeplabcuts_names_what_it_holds(tmp_path: Path) -> None:
    two = tmp_path / "two.h5"
    _table(None, pd.RangeIndex(2)).to_hdf(two, key="a", format="table", mode="w")
    _table(None, pd.RangeIndex(2)).to_hdf(two, key="b", format="table", mode="a")
    with pytest.raises(FormatError, match=r"two\.h5: not a DeepLabCut predictions file: .*'/a'"):
        read_deeplabcut_csv(two)
    flat = tmp_path / "flat.h5"
    pd.DataFrame({"x": [1.0], "y": [2.0]}).to_hdf(flat, key="df_with_missing", format="table")
    with pytest.raises(FormatError, match=r"flat\.h5: the table's columns are \[None\]"):
        read_deeplabcut_csv(flat)
    with pytest.raises(FormatError, match=r"gone\.h5: no such file"):
        read_deeplabcut_csv(tmp_path / "gone.h5")


def test_read_without_pandas_or_pytables(tmp_path: Path, monkeypatch) -> None:
    h5 = tmp_path / "camA.h5"
    _table(None, pd.RangeIndex(2)).to_hdf(h5, key="df_with_missing", format="table", mode="w")
    want = read_deeplabcut_csv(h5)
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas fails
    monkeypatch.setitem(sys.modules, "tables", None)
    got = read_deeplabcut_csv(h5)
    assert got.frames == want.frames and bool((got.people[1] == want.people[1]).all())


def test_without_h5py_the_error_says_what_to_install(tmp_path: Path, monkeypatch) -> None:
    h5 = tmp_path / "camA.h5"
    _table(None, pd.RangeIndex(2)).to_hdf(h5, key="df_with_missing", format="table", mode="w")
    monkeypatch.setitem(sys.modules, "h5py", None)  # import h5py fails
    with pytest.raises(FormatError, match=r"camA\.h5: .*fusepose\[deeplabcut\].*save_as_csv=True"):
        read_deeplabcut_csv(h5)


class _Runs:
    """Unpickling this calls ``os.getcwd``: what a crafted file could do with ``os.system``."""

    def __reduce__(self):
        import os

        return (os.getcwd, ())


def test_a_pickle_that_would_run_code_is_refused(tmp_path: Path) -> None:
    import pickle

    h5py = pytest.importorskip("h5py")
    h5 = tmp_path / "camA.h5"
    _table(None, pd.RangeIndex(2)).to_hdf(h5, key="df_with_missing", format="table", mode="w")
    with h5py.File(h5, "a") as f:  # the block's column names replaced by a pickle naming a call
        f["df_with_missing/table"].attrs["values_block_0_kind"] = np.bytes_(
            pickle.dumps(_Runs(), protocol=0)
        )
    where = r"camA\.h5:/df_with_missing/table attribute 'values_block_0_kind'"
    with pytest.raises(UnsafePickleError, match=where + r".*getcwd.*could run code"):
        read_deeplabcut_csv(h5)


def test_table_of_two_value_blocks_and_an_image_path_index(tmp_path: Path) -> None:
    """Columns of two dtypes are two blocks in the file; an index of image paths is strings."""
    index = pd.Index([f"labeled-data/v1/img{i:04d}.png" for i in (7, 8, 9)])
    table = _table(None, index)
    table[("DLC_resnet50", "nose", "likelihood")] = table[
        ("DLC_resnet50", "nose", "likelihood")
    ].astype(np.float32)
    h5, csv = tmp_path / "camA.h5", tmp_path / "camA.csv"
    table.to_hdf(h5, key="df_with_missing", format="table", mode="w")
    table.to_csv(csv)
    with pytest.importorskip("h5py").File(h5) as f:
        assert "values_block_1" in f["df_with_missing/table"].dtype.names
    got, want = read_deeplabcut_csv(h5), read_deeplabcut_csv(csv)
    assert got.frames == want.frames == [7, 8, 9]
    for a, b in zip(got.people, want.people, strict=True):
        assert bool((a == b).all())
