"""The protocols as data: the paper's splits, sequence names, stream alignment."""

from __future__ import annotations

import pytest

from fusepose.data.protocols import HUMAN36M, TOTALCAPTURE, align_streams, tc_short_name


def test_totalcapture_protocol_is_the_papers():
    p = TOTALCAPTURE
    assert p.cameras == ("1", "3", "5", "7") and p.stride == 8 and p.align == "start"
    assert p.test_sequences == ("walking2", "acting3", "freestyle3")
    assert p.seen_subjects == ("S1", "S2", "S3") and p.test_subjects[-2:] == ("S4", "S5")
    assert len(p.train_sequences) == 10 and "running1" in p.train_sequences
    assert [tc_short_name(s) for s in p.test_sequences] == ["W2", "A3", "FS3"]
    assert tc_short_name("ROM1") == "ROM1"


def test_human36m_protocol_and_skips():
    assert HUMAN36M.train_subjects == ("S1", "S5", "S6", "S7", "S8")
    assert HUMAN36M.test_subjects == ("S9", "S11") and not HUMAN36M.is_seen("S9")
    assert "54138969" in HUMAN36M.skip_reason("S11", "Directions-2")
    assert HUMAN36M.skip_reason("S9", "Directions-1") is None
    assert set(HUMAN36M.describe()["skipped"]) == {
        "S9/Greeting-2",
        "S9/SittingDown-2",
        "S9/Waiting-1",
        "S11/Directions-2",
    }


def test_align_streams_start_and_end():
    assert align_streams({"gt": 100, "imu": 103}, "start") == (100, {"gt": 0, "imu": 0})
    assert align_streams({"gt": 100, "imu": 103, "video": 101}, "end") == (
        100,
        {"gt": 0, "imu": 3, "video": 1},
    )
    with pytest.raises(ValueError, match="align"):
        align_streams({"gt": 1}, "middle")
    with pytest.raises(ValueError, match="stride"):
        TOTALCAPTURE.with_options(stride=0)
    assert TOTALCAPTURE.with_options(4, "end").describe()["align"] == "end"
