"""The paper's evaluation protocols (Sec. IV-A) as data, and the synchronisation of streams.

- Total Capture (:data:`TOTALCAPTURE`): cameras 1, 3, 5, 7; train on S1-S3, ROM1-3, Walking1,3,
  Freestyle1,2, Acting1,2, Running1, all frames; test on Walking2, Acting3, Freestyle3 of S1-S5,
  every 8th frame; S1-S3 are the *seen* subjects, S4-S5 the *unseen* ones; MPJPE in mm in the
  world frame, no alignment.
- Human3.6M (:data:`HUMAN36M`): train S1, S5, S6, S7, S8, test S9, S11 (all unseen), every 8th
  frame of the ground truth (of the labelled frames, when a labels file holds a subset); the damaged
  sequences S9 Greeting-2, SittingDown-2, Waiting-1 and S11 Directions-2 (no camera 54138969) are
  skipped with a note.

The streams of a Total Capture sequence (Vicon ground truth, IMUs, videos) differ in length by a
few frames and the dataset does not say how they line up. :func:`align_streams` makes the choice
explicit: ``"start"`` (frame ``k`` of every stream is the same instant, truncated to the shortest;
the most used public loader) or ``"end"`` (the streams end together).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

__all__ = ["Protocol", "TOTALCAPTURE", "HUMAN36M", "align_streams", "tc_short_name"]

ALIGNS = ("start", "end")


@dataclass(frozen=True)
class Protocol:
    """One dataset's split and evaluation choices.

    Attributes:
        dataset: ``"totalcapture"`` or ``"human36m"``.
        train_subjects / test_subjects: subject names (``"S1"``...).
        seen_subjects: test subjects also in the training split (Table I's *seen* columns).
        train_sequences / test_sequences: sequence names (lower case for Total Capture); empty
            means every sequence of the subject.
        cameras: the camera names used (Total Capture numbers them from 1).
        stride: evaluate every ``stride``-th frame of the test sequences.
        align: ``"start"`` or ``"end"`` (:func:`align_streams`).
        skipped: ``(subject, sequence)`` -> why it is left out.
    """

    dataset: str
    train_subjects: tuple[str, ...]
    test_subjects: tuple[str, ...]
    seen_subjects: tuple[str, ...]
    train_sequences: tuple[str, ...]
    test_sequences: tuple[str, ...]
    cameras: tuple[str, ...]
    stride: int = 8
    align: str = "start"
    skipped: Mapping[tuple[str, str], str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.stride < 1:
            raise ValueError(f"stride must be >= 1, got {self.stride}")
        if self.align not in ALIGNS:
            raise ValueError(f"align must be one of {ALIGNS}, got {self.align!r}")

    def with_options(self, stride: int | None = None, align: str | None = None) -> Protocol:
        """A copy with ``stride`` / ``align`` changed where given."""
        return replace(
            self,
            stride=self.stride if stride is None else int(stride),
            align=self.align if align is None else align,
        )

    def is_seen(self, subject: str) -> bool:
        return subject in self.seen_subjects

    def skip_reason(self, subject: str, sequence: str) -> str | None:
        return self.skipped.get((subject, sequence))

    def describe(self) -> dict:
        """The protocol's choices, JSON-ready (copied into ``metrics.json``)."""
        return {
            "dataset": self.dataset,
            "train_subjects": list(self.train_subjects),
            "test_subjects": list(self.test_subjects),
            "seen_subjects": list(self.seen_subjects),
            "test_sequences": list(self.test_sequences),
            "cameras": list(self.cameras),
            "stride": self.stride,
            "align": self.align,
            "skipped": {f"{s}/{q}": why for (s, q), why in self.skipped.items()},
        }


TOTALCAPTURE = Protocol(
    dataset="totalcapture",
    train_subjects=("S1", "S2", "S3"),
    test_subjects=("S1", "S2", "S3", "S4", "S5"),
    seen_subjects=("S1", "S2", "S3"),
    train_sequences=(
        "rom1",
        "rom2",
        "rom3",
        "walking1",
        "walking3",
        "freestyle1",
        "freestyle2",
        "acting1",
        "acting2",
        "running1",
    ),
    test_sequences=("walking2", "acting3", "freestyle3"),
    cameras=("1", "3", "5", "7"),
)

HUMAN36M = Protocol(
    dataset="human36m",
    train_subjects=("S1", "S5", "S6", "S7", "S8"),
    test_subjects=("S9", "S11"),
    seen_subjects=(),
    train_sequences=(),
    test_sequences=(),
    cameras=("54138969", "55011271", "58860488", "60457274"),
    skipped={
        ("S9", "Greeting-2"): "damaged ground truth (known problem of the release)",
        ("S9", "SittingDown-2"): "damaged ground truth (known problem of the release)",
        ("S9", "Waiting-1"): "damaged ground truth (known problem of the release)",
        ("S11", "Directions-2"): "camera 54138969 is missing",
    },
)

_TC_KINDS = {"walking": "W", "acting": "A", "freestyle": "FS", "rom": "ROM", "running": "R"}


def tc_short_name(sequence: str) -> str:
    """The paper's name of a Total Capture sequence: ``walking2 -> W2``, ``freestyle3 -> FS3``."""
    low = sequence.lower()
    kind = low.rstrip("0123456789")
    return _TC_KINDS.get(kind, kind.upper()) + low[len(kind) :]


def align_streams(lengths: Mapping[str, int], align: str = "start") -> tuple[int, dict[str, int]]:
    """The common length of several streams and each stream's first frame under ``align``.

    Args:
        lengths: stream name -> frame count (e.g. ``{"gt": 4000, "imu": 4003}``).
        align: ``"start"``: every stream starts at its frame 0 and the longer ones are cut at
            the end; ``"end"``: the streams end together and the longer ones lose their first
            frames.

    Returns:
        ``(n, offsets)``: frame ``offsets[s] + k`` of stream ``s`` is instant ``k < n``.
    """
    if align not in ALIGNS:
        raise ValueError(f"align must be one of {ALIGNS}, got {align!r}")
    if not lengths:
        raise ValueError("align_streams needs at least one stream")
    n = min(int(v) for v in lengths.values())
    if align == "start":
        return n, {k: 0 for k in lengths}
    return n, {k: int(v) - n for k, v in lengths.items()}
