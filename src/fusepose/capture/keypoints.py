"""Detector keypoint layouts -> fusepose skeletons, and OpenPose JSON folders -> arrays.

Layouts (:data:`LAYOUTS`): OpenPose ``"body25"``, ``"body25b"`` (the experimental model Pose2Sim
uses, :data:`fusepose.io.openpose.BODY_25B`), ``"coco18"`` (OpenPose's COCO model, and AlphaPose's
OpenPose-style output, :data:`fusepose.io.openpose.COCO_18`), ``"coco17"``, ``"halpe26"`` and
``"wholebody"`` (COCO-WholeBody's 23 body keypoints; these three in :mod:`fusepose.io.mmpose`),
``"blazepose"`` (MediaPipe Pose's 33 landmarks, :data:`fusepose.io.freemocap.BLAZEPOSE_33`); any
other tuple of names works with a user map. A target joint is the mean of one or more source
keypoints (:func:`keypoint_map`):

- ``totalcapture16``: ``root`` the hip midpoint (BODY_25's own ``MidHip``), ``belly`` the mean of
  hips and shoulders (half way from pelvis to shoulder centre), ``neck`` the detector's ``Neck``
  where it has one else the shoulder midpoint, ``nose``; limbs one to one. OpenPose's MPI model
  (``"mpi15"``) has no nose and its ``Neck`` is the upper neck: ``neck`` is the shoulder
  midpoint and the head's end its ``Head``, the head top (so that bone points up, not forward).
- ``human36m17``: ``Pelvis`` as ``root``, ``Spine`` as ``belly``, ``Thorax`` as ``neck``,
  ``Neck/Nose`` the nose (MPI: its upper neck), ``Head`` BODY_25B's or MPI's head top, else
  (BODY_25, COCO) the ear midpoint.

Confidences of a mean are combined by ``"min"`` (default: a midpoint is as good as its worst end)
or ``"product"`` (independent errors); a target joint is missing (NaN, confidence 0) as soon as one
of its sources is.

:func:`read_openpose_folders` reads one folder of OpenPose ``*.json`` per camera into
``(T, V, J_src, 2)`` pixels and ``(T, V, J_src)`` confidences, choosing one person per file.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import torch

from fusepose.io.errors import FormatError, unreadable_message
from fusepose.io.freemocap import BLAZEPOSE_33
from fusepose.io.mmpose import COCO_17, COCO_WHOLEBODY_BODY, HALPE_26
from fusepose.io.openpose import BODY_25B, COCO_18, MPI_15, read_openpose_files, read_openpose_json
from fusepose.skeleton import Skeleton

BODY_25 = (
    "Nose",
    "Neck",
    "RShoulder",
    "RElbow",
    "RWrist",
    "LShoulder",
    "LElbow",
    "LWrist",
    "MidHip",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "REye",
    "LEye",
    "REar",
    "LEar",
    "LBigToe",
    "LSmallToe",
    "LHeel",
    "RBigToe",
    "RSmallToe",
    "RHeel",
)
#: Detector keypoint orders by name.
LAYOUTS: dict[str, tuple[str, ...]] = {
    "body25": BODY_25,
    "body25b": BODY_25B,
    "coco18": COCO_18,
    "mpi15": MPI_15,
    "coco17": COCO_17,
    "halpe26": HALPE_26,
    "wholebody": COCO_WHOLEBODY_BODY,
    "blazepose": BLAZEPOSE_33,
}

#: Presets by keypoint count, the first the default where two share one (BODY_25B and BODY_25:
#: told apart by :func:`fusepose.capture.vision_inputs.layout_fit`). OpenPose-
#: style JSON holds any of them: Pose2Sim writes its RTMPose HALPE-26 and COCO-WholeBody 133
#: detections in OpenPose's format, AlphaPose its COCO-17 as OpenPose's COCO-18; MediaPipe's 33
#: BlazePose landmarks may come that way too. Whole-body counts (:data:`WHOLE_BODY`) are read as
#: their body keypoints.
LAYOUTS_BY_COUNT: dict[int, tuple[str, ...]] = {
    25: ("body25b", "body25"),
    18: ("coco18",),
    17: ("coco17",),
    15: ("mpi15",),
    26: ("halpe26",),
    133: ("wholebody",),
    135: ("body25b",),
    136: ("halpe26",),
    33: ("blazepose",),
    543: ("blazepose",),
    553: ("blazepose",),
}

#: Whole-body keypoint counts -> the layout of their body keypoints, which come first (hands and
#: face follow): COCO-WholeBody 133 (its 23 body keypoints), OpenPose's BODY_135 (BODY_25B's 25)
#: and Halpe 136 (AlphaPose's ``halpe136`` models, MMPose's ``halpe``: HALPE-26, then 68 face and
#: 42 hand keypoints) and MediaPipe Holistic's 543 or 553 (BlazePose's 33, then hands and face).
WHOLE_BODY: dict[int, str] = {
    133: "wholebody",
    135: "body25b",
    136: "halpe26",
    543: "blazepose",
    553: "blazepose",
}


def body_part(count: int, names: tuple[str, ...]) -> bool:
    """Whether a file of ``count`` keypoints per person is read as ``names`` by keeping its first
    ``len(names)`` (a whole-body file of :data:`WHOLE_BODY` read with its body layout)."""
    return count in WHOLE_BODY and LAYOUTS[WHOLE_BODY[count]] == names


_HIPS, _SHOULDERS = ("LHip", "RHip"), ("LShoulder", "RShoulder")
_LIMBS = {
    "hip": "Hip",
    "kne": "Knee",
    "ank": "Ankle",
    "sho": "Shoulder",
    "elb": "Elbow",
    "wri": "Wrist",
}


def _default_map(skeleton: str, layout: Sequence[str]) -> dict[str, tuple[str, ...]]:
    has = set(layout)
    root = ("MidHip",) if "MidHip" in has else ("Hip",) if "Hip" in has else _HIPS
    # MPI's Neck is the upper neck under its Head (the head top), not the shoulders' base
    upper_neck = "Head" in has and "Nose" not in has
    neck = ("Neck",) if "Neck" in has and not upper_neck else _SHOULDERS
    nose = ("Head",) if upper_neck else ("Nose",)
    if skeleton == "totalcapture16":
        out = {"root": root, "belly": _HIPS + _SHOULDERS, "neck": neck, "nose": nose}
        for side, full in (("l", "L"), ("r", "R")):
            out.update({side + k: (full + v,) for k, v in _LIMBS.items()})
        return out
    if skeleton == "human36m17":
        head = ("Head",) if "Head" in has else ("LEar", "REar")
        out = {
            "Pelvis": root,
            "Spine": _HIPS + _SHOULDERS,
            "Thorax": neck,
            "Neck/Nose": ("Neck",) if upper_neck else ("Nose",),
            "Head": head,
        }
        names = {
            "Hip": "Hip",
            "Knee": "Knee",
            "Ank": "Ankle",
            "Sho": "Shoulder",
            "Elb": "Elbow",
            "Wri": "Wrist",
        }
        for side in ("L", "R"):
            out.update({side + k: (side + v,) for k, v in names.items()})
        return out
    raise ValueError(f"no default keypoint map for skeleton {skeleton!r}; give map=")


@dataclass(frozen=True)
class KeypointMap:
    """Which source keypoints make each target joint (their mean).

    Attributes:
        layout: the ``J_src`` source keypoint names, in detector order.
        skeleton: the target skeleton (``J`` joints).
        sources: per target joint, the indices of its source keypoints.
    """

    layout: tuple[str, ...]
    skeleton: Skeleton
    sources: tuple[tuple[int, ...], ...]

    def index_tensors(
        self, device: torch.device | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(J, S)`` source indices (padded with 0) and ``(J, S)`` bool mask of real entries."""
        S = max(len(s) for s in self.sources)
        idx = torch.zeros(len(self.sources), S, dtype=torch.long, device=device)
        mask = torch.zeros(len(self.sources), S, dtype=torch.bool, device=device)
        for j, src in enumerate(self.sources):
            idx[j, : len(src)] = torch.tensor(src, dtype=torch.long)
            mask[j, : len(src)] = True
        return idx, mask


def resolve_layout(layout: str | Sequence[str]) -> tuple[str, ...]:
    """A layout name of :data:`LAYOUTS`, a comma-separated string or a sequence of names ->
    names."""
    if isinstance(layout, str) and "," in layout:
        layout = [n.strip() for n in layout.split(",") if n.strip()]
    if isinstance(layout, str):
        key = layout.lower().replace("_", "").replace("-", "")
        if key not in LAYOUTS:
            raise ValueError(
                f"unknown keypoint layout {layout!r}; choose one of {sorted(LAYOUTS)} "
                "or give the keypoint names"
            )
        return LAYOUTS[key]
    names = tuple(layout)
    if len(set(names)) != len(names):
        raise ValueError(f"layout names repeat: {names}")
    return names


def keypoint_map(
    layout: str | Sequence[str],
    skeleton: str | Skeleton = "totalcapture16",
    map: Mapping[str, str | Sequence[str]] | None = None,
) -> KeypointMap:
    """Build the map from a detector layout to a skeleton.

    Args:
        layout: ``"body25"``, ``"body25b"``, ``"coco17"`` or the detector's keypoint names.
        skeleton: a preset name or a :class:`Skeleton`.
        map: optional ``target joint -> source name(s)``; entries override the preset's default
            map. A joint without an entry that the layout names itself maps to that keypoint
            (a layout of the skeleton's own joint names needs no map).

    Raises:
        ValueError: naming a target joint without sources or a source name not in the layout.
    """
    names = resolve_layout(layout)
    skel = Skeleton.preset(skeleton) if isinstance(skeleton, str) else skeleton
    preset = (
        skeleton
        if isinstance(skeleton, str)
        else next(
            (p for p in ("totalcapture16", "human36m17") if Skeleton.preset(p).names == skel.names),
            None,
        )
    )
    table: dict[str, tuple[str, ...]] = {}
    if preset is not None:
        table = {
            j: src for j, src in _default_map(preset, names).items() if all(s in names for s in src)
        }  # a custom layout keeps what it can
    for joint, src in (map or {}).items():
        if joint not in skel.names:
            raise ValueError(f"map: {joint!r} is not a joint of the skeleton {list(skel.names)}")
        table[joint] = (src,) if isinstance(src, str) else tuple(src)
    where = {n: i for i, n in enumerate(names)}
    sources = []
    for joint in skel.names:
        src = table.get(joint) or ((joint,) if joint in where else None)
        if not src:
            raise ValueError(
                f"map: no source keypoints for joint {joint!r}; give map={{{joint!r}: "
                "[source names]}"
            )
        missing = [s for s in src if s not in where]
        if missing:
            raise ValueError(
                f"map: joint {joint!r} uses {missing}, not in the layout {list(names)}"
            )
        sources.append(tuple(where[s] for s in src))
    return KeypointMap(names, skel, tuple(sources))


def map_keypoints(
    points: torch.Tensor,
    confidences: torch.Tensor,
    kmap: KeypointMap,
    combine: str = "min",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Source keypoints -> target joints (means of their sources), 2D or 3D alike.

    Args:
        points: ``(..., J_src, C)`` coordinates (pixels or mm); NaN where missing.
        confidences: ``(..., J_src)`` in ``[0, 1]``; 0 where missing.
        kmap: from :func:`keypoint_map`.
        combine: ``"min"`` or ``"product"`` of the sources' confidences.

    Returns:
        ``(..., J, C)`` points and ``(..., J)`` confidences; a joint with any missing source
        (non-finite point or confidence 0) is NaN with confidence 0.
    """
    if combine not in ("min", "product"):
        raise ValueError(f"combine must be 'min' or 'product', got {combine!r}")
    J_src = len(kmap.layout)
    if points.ndim < 2 or points.shape[-2] != J_src:
        raise ValueError(
            f"points must have shape (..., J_src={J_src}, C), got {tuple(points.shape)}"
        )
    if confidences.shape != points.shape[:-1]:
        raise ValueError(
            f"confidences must have shape {tuple(points.shape[:-1])}, "
            f"got {tuple(confidences.shape)}"
        )
    idx, mask = kmap.index_tensors(points.device)
    pts = points[..., idx, :]  # (..., J, S, C)
    conf = confidences.to(points.dtype)[..., idx]  # (..., J, S)
    present = torch.isfinite(pts).all(-1) & (conf > 0) | ~mask
    ok = present.all(-1)
    m = mask.to(points.dtype)
    mean = (torch.where(mask[..., None], pts, 0.0)).sum(-2) / m.sum(-1)[:, None]
    if combine == "min":
        c = torch.where(mask, conf, torch.inf).amin(-1)
    else:
        c = torch.where(mask, conf, 1.0).prod(-1)
    return torch.where(ok[..., None], mean, torch.nan), torch.where(ok, c, 0.0)


# ------------------------------------------------------------------ OpenPose folders
@dataclass
class CaptureDetections:
    """2D detections of one capture: ``T`` frames, ``V`` cameras, ``J_src`` keypoints.

    Attributes:
        points: ``(T, V, J_src, 2)`` pixels (as detected, distorted), NaN where missing.
        confidences: ``(T, V, J_src)``, 0 where missing.
        frames: ``(T,)`` frame numbers (read from the file names).
        missing: ``(T, V)`` True where a camera has no file or no person for the frame.
        num_people: ``(T, V)`` people in each file.
        layout: the keypoint names.
        cameras: the folder names.
        unreadable: the errors of the files that could not be read (``file:line: ...``); their
            frames are ``missing`` in that camera.
    """

    points: torch.Tensor
    confidences: torch.Tensor
    frames: torch.Tensor
    missing: torch.Tensor
    num_people: torch.Tensor
    layout: tuple[str, ...]
    cameras: tuple[str, ...]
    unreadable: tuple[str, ...] = ()


_NUM = re.compile(r"(\d+)(?!.*\d)")


def _frame_files(folder: Path) -> dict[int, Path]:
    if not folder.is_dir():
        raise ValueError(f"keypoints folder {folder} does not exist")
    out: dict[int, Path] = {}
    for p in sorted(folder.glob("*.json")):
        stem = p.name.removesuffix(".json").removesuffix("_keypoints")
        m = _NUM.search(stem)
        if m is None:
            raise FormatError(f"{p}:1: no frame number in the file name")
        n = int(m.group(1))
        if n in out:
            raise FormatError(f"{p}:1: frame {n} also in {out[n].name}")
        out[n] = p
    if not out:
        raise ValueError(f"keypoints folder {folder} holds no .json files")
    return out


def _choose_people(kp: list[torch.Tensor], select: str) -> tuple[torch.Tensor, list[int]]:
    """One camera's files ``P_t x (P, J, 3)`` -> ``(T, J, 3)`` (NaN rows where nobody), and the
    frames where the choice switched people.

    A keypoint is seen when its x, y and confidence are finite and the confidence is > 0; a
    keypoint that is not (NaN, Infinity) counts as missing: it lowers its person's score by its
    share, it never disqualifies the person or makes them win.
    ``"confidence"``: the person of highest mean confidence in each file (vectorised over frames);
    a frame where that person is not the one closest to the previous frame's choice is reported
    as a switch. ``"track"``: the first frame's most confident person, then in each frame the
    person closest (mean pixel distance over keypoints seen in both) to the previous choice; a
    sequential dependency, so a loop over frames (files are read one by one anyway).
    """
    T = len(kp)
    J = max((k.shape[1] for k in kp if k.numel()), default=0)
    Pm = max((k.shape[0] for k in kp), default=0)
    full = torch.full((T, max(Pm, 1), J, 3), torch.nan, dtype=torch.float64)
    exists = torch.zeros(T, max(Pm, 1), dtype=torch.bool)
    for t, k in enumerate(kp):
        if k.numel():
            full[t, : k.shape[0]] = k
            exists[t, : k.shape[0]] = True
    seen = torch.isfinite(full).all(-1) & (full[..., 2] > 0)
    score = torch.where(seen, full[..., 2], 0.0).sum(-1) / max(J, 1)
    score = torch.where(exists, score, -1.0)
    best = score.argmax(-1)

    def nearest(t: int | slice, prev: torch.Tensor, prev_seen: torch.Tensor) -> torch.Tensor:
        """``(..., P)`` mean pixel distance of each person at ``t`` to ``prev (..., J, 3)``."""
        both = seen[t] & prev_seen[..., None, :]
        d = (full[t, ..., :2] - prev[..., None, :, :2]).norm(dim=-1)
        d = torch.where(both, d, 0.0).sum(-1) / both.sum(-1).clamp_min(1)
        return torch.where(exists[t] & both.any(-1), d, torch.inf)

    switched: list[int] = []
    if select == "track" and Pm > 1:
        prev = prev_seen = None
        for t in range(T):
            if prev is not None and bool(exists[t].any()):
                d = nearest(t, prev, prev_seen)
                if bool(torch.isfinite(d).any()):
                    best[t] = d.argmin()
            if bool(exists[t].any()):
                prev, prev_seen = full[t, best[t]], seen[t, best[t]]
    elif Pm > 1 and T > 1:
        steps = torch.arange(T - 1)
        d = nearest(slice(1, None), full[steps, best[:-1]], seen[steps, best[:-1]])
        crowd = exists[1:].sum(-1) >= 2
        moved = crowd & torch.isfinite(d).any(-1) & (d.argmin(-1) != best[1:])
        switched = (moved.nonzero()[:, 0] + 1).tolist()
    return full[torch.arange(T), best], switched


def _layout_of_files(files: list[dict[int, Path]]) -> tuple[str, ...]:
    """The preset layout of the first readable file with a person, by its keypoint count."""
    unreadable: list[str] = []
    for by_frame in files:
        for path in by_frame.values():
            try:
                k = read_openpose_json(path)
            except FormatError as e:  # unreadable: read_openpose_folders reports it
                unreadable.append(str(e))
                continue
            if not k.numel():
                continue
            fits = LAYOUTS_BY_COUNT.get(k.shape[1])
            if fits is None:
                raise FormatError(
                    f"{path}:1: {k.shape[1]} keypoints per person match no known layout "
                    f"({', '.join(f'{n}: {c}' for c, ns in LAYOUTS_BY_COUNT.items() for n in ns)}"
                    "); give the layout's keypoint names"
                )
            return LAYOUTS[fits[0]]
    why = f" ({unreadable_message(unreadable)})" if unreadable else ""
    raise ValueError(f"nobody was detected in any camera's files: no layout to read{why}")


def read_openpose_folders(
    folders: Sequence[str | PathLike[str]],
    layout: str | Sequence[str] = "body25b",
    select: str = "confidence",
    warn: bool = True,
) -> CaptureDetections:
    """Read one folder of OpenPose JSON files per camera.

    Frames are matched across cameras by the last number in each file name (``cam01.0042.json``,
    ``name_000000000042_keypoints.json``); the union of the frame numbers is returned. A frame a
    camera lacks, or where it detected nobody, is NaN with confidence 0 and flagged in ``missing``
    (and, with ``warn``, reported in a warning): no frame is dropped. A non-finite value (NaN,
    Infinity) makes its keypoint missing, not its person; with ``warn``, a frame where the most
    confident person is not the one closest to the previous choice is reported (a switch). A
    keypoint with a coordinate exactly 0 is missing too: OpenPose writes ``(0, 0, 0)`` for
    undetected keypoints and sometimes ``(0, y, c)`` with ``c > 0`` (seen in the Pose2Sim demo: a
    nose at ``x = 0``).

    Args:
        folders: ``V`` folders, in the order of the rig's cameras.
        layout: the detector's keypoint layout (:func:`resolve_layout`), checked against the
            files; ``"auto"``: the preset of the files' keypoint count
            (:data:`LAYOUTS_BY_COUNT`, 25 read as BODY_25B).
        select: ``"confidence"`` (the most confident person in each file) or ``"track"`` (the
            person closest to the previous frame's choice).

    Returns:
        :class:`CaptureDetections` with ``points (T, V, J_src, 2)`` and
        ``confidences (T, V, J_src)``.
    """
    if select not in ("confidence", "track"):
        raise ValueError(f"select must be 'confidence' or 'track', got {select!r}")
    if not folders:
        raise ValueError("keypoints folders must not be empty")
    files = [_frame_files(Path(f)) for f in folders]
    names = _layout_of_files(files) if layout == "auto" else resolve_layout(layout)
    frames = sorted(set().union(*files))
    T, V, J = len(frames), len(files), len(names)
    points = torch.full((T, V, J, 2), torch.nan, dtype=torch.float64)
    conf = torch.zeros(T, V, J, dtype=torch.float64)
    people = torch.zeros(T, V, dtype=torch.long)
    switched: dict[str, list[int]] = {}
    unreadable: list[str] = []
    for v, by_frame in enumerate(files):
        kp = []
        read, bad = read_openpose_files([by_frame[n] for n in frames if n in by_frame])
        unreadable += bad
        found = iter(read)
        for t, n in enumerate(frames):
            k = next(found) if n in by_frame else torch.zeros(0, J, 3)
            if k.numel() and body_part(k.shape[1], names):
                k = k[:, :J]  # a whole-body file: its body keypoints come first
            if k.numel() and k.shape[1] != J:
                fits = LAYOUTS_BY_COUNT.get(k.shape[1], ())
                hint = f" (--layout {fits[0]}, or auto)" if fits else ""
                raise FormatError(
                    f"{by_frame[n]}:1: {k.shape[1]} keypoints per person, layout has {J}{hint}"
                )
            people[t, v] = k.shape[0]
            kp.append(k)
        chosen, moved = _choose_people(kp, select)
        if moved:
            switched[Path(folders[v]).name] = moved
        if chosen.shape[1] == J:
            ok = (
                torch.isfinite(chosen).all(-1)
                & (chosen[..., 2] > 0)
                & (chosen[..., :2] != 0).all(-1)
            )
            points[:, v] = torch.where(ok[..., None], chosen[..., :2], torch.nan)
            conf[:, v] = torch.where(ok, chosen[..., 2], 0.0)
    missing = people == 0
    if warn and switched:
        where = "; ".join(
            f"{cam}: frames {[frames[t] for t in ts[:10]]}"
            + (f" and {len(ts) - 10} more" if len(ts) > 10 else "")
            for cam, ts in switched.items()
        )
        warnings.warn(
            f"the most confident person is not the one closest to the previous "
            f"frame's choice (the selection switched people) in {where}; "
            "select='track' follows one person",
            stacklevel=2,
        )
    if warn and bool(missing.any()):
        lost = {
            Path(folders[v]).name: [frames[t] for t in missing[:, v].nonzero()[:, 0].tolist()]
            for v in range(V)
            if bool(missing[:, v].any())
        }
        short = {
            k: (f"{len(v)} frames: {v[:10]}" + (" ..." if len(v) > 10 else ""))
            for k, v in lost.items()
        }
        warnings.warn(f"no detection (kept as NaN, confidence 0) in {short}", stacklevel=2)
    if warn and unreadable:
        warnings.warn(unreadable_message(unreadable), stacklevel=2)
    return CaptureDetections(
        points,
        conf,
        torch.tensor(frames),
        missing,
        people,
        names,
        tuple(Path(f).name for f in folders),
        tuple(unreadable),
    )
