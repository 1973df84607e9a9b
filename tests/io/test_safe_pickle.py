"""The restricted unpickler: numpy data and plain containers load, anything else is refused."""

from __future__ import annotations

import collections
import os
import pickle

import numpy as np
import pytest

from fusepose.io.errors import FormatError
from fusepose.io.safe_pickle import UnsafePickleError, load_npy, load_npz, safe_loads


class Payload:
    """An object whose unpickling would run code."""

    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_dicts_of_arrays_records_and_scalars_round_trip(tmp_path):
    rec = np.zeros((2, 3), dtype=[("R", np.float32, (3, 3)), ("dist", np.float64, (5,))])
    rec["dist"] = 1.5
    value = {
        "names": ["S1", "S9"],
        "cams": rec,
        "n": np.int64(3),
        "x": np.float32(2.5),
        "nested": {"a": (1, 2.0, "b"), "s": {1, 2}},
        "od": collections.OrderedDict(k=1),
    }
    np.save(tmp_path / "d.npy", value, allow_pickle=True)
    got = load_npy(tmp_path / "d.npy")
    assert got["names"] == ["S1", "S9"] and got["n"] == 3 and got["x"] == np.float32(2.5)
    assert got["cams"].dtype == rec.dtype and np.array_equal(got["cams"], rec)
    assert got["nested"] == {"a": (1, 2.0, "b"), "s": {1, 2}} and got["od"] == {"k": 1}
    np.savez_compressed(
        tmp_path / "z.npz", positions_3d={"S1": {"Walk": np.ones((4, 32, 3))}}, plain=np.arange(5)
    )
    z = load_npz(tmp_path / "z.npz")
    assert z["positions_3d"]["S1"]["Walk"].shape == (4, 32, 3)
    assert z["plain"].tolist() == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_every_pickle_protocol_of_numpy_data(protocol):
    value = {"a": np.arange(6.0).reshape(2, 3), "b": np.str_("x"), "c": b"bytes"}
    got = safe_loads(pickle.dumps(value, protocol=protocol))
    assert np.array_equal(got["a"], value["a"]) and got["b"] == "x" and got["c"] == b"bytes"


def test_an_object_is_refused_with_its_name(tmp_path):
    path = tmp_path / "labels.npy"
    np.save(path, {"table": Payload()}, allow_pickle=True)
    with pytest.raises(UnsafePickleError, match=r"labels\.npy: the pickle refers to posix\.system"):
        load_npy(path)
    np.savez(tmp_path / "bad.npz", positions_3d={"S1": Payload()})
    with pytest.raises(UnsafePickleError, match=r"bad\.npz\[positions_3d\.npy\]"):
        load_npz(tmp_path / "bad.npz")


def test_truncated_and_foreign_files(tmp_path):
    path = tmp_path / "t.npy"
    np.save(path, {"a": np.arange(1000.0)}, allow_pickle=True)
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(FormatError, match=r"t\.npy: not a readable numpy pickle"):
        load_npy(path)
    (tmp_path / "x.npy").write_text("hello")
    with pytest.raises(FormatError, match=r"x\.npy: not a \.npy file"):
        load_npy(tmp_path / "x.npy")


def test_a_pickle_claiming_more_memory_than_there_is_is_a_format_error():
    """A damaged length field (BINBYTES8 of 2^60 bytes): a FormatError naming the file, not a
    MemoryError out of the reader."""
    huge = b"\x80\x04\x8e" + (2**60).to_bytes(8, "little")
    with pytest.raises(FormatError, match=r"cam0\.pickle: a damaged pickle \(MemoryError\)"):
        safe_loads(huge, "cam0.pickle")
