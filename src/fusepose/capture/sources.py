"""Detection sources of a capture: OpenPose, MMPose/RTMPose, AlphaPose or DeepLabCut files, one
person or all.

:func:`read_views` reads one source per camera (:data:`INPUT_FORMATS`, or ``"auto"``: a folder
of JSON files holding OpenPose's ``people`` key is OpenPose, EasyMocap's ``annots`` key EasyMocap,
AlphaPose's ``bodies`` key (``--format cmu``) AlphaPose, other JSON is MMPose; a JSON list of
``image_id`` + ``keypoints`` entries, or an object of images whose ``version`` names AlphaPose,
is AlphaPose; ``.csv`` is DeepLabCut; ``.npy`` is FreeMoCap's array of every camera,
:mod:`fusepose.io.freemocap`; a folder of ``.txt`` files is Ultralytics YOLO's labels,
:mod:`fusepose.io.yolo`, one camera per video whose files it holds; their normalised
coordinates are made pixels by the rig's image sizes).
:func:`resolve_layout_of` names their keypoints: a layout given by name or names,
or ``"auto"``: the names a file states (DeepLabCut body parts through
:func:`fusepose.io.deeplabcut.canonical_names`, MMPose ``meta_info``), else MMPose's set by its
keypoint count (:data:`fusepose.capture.keypoints.LAYOUTS_BY_COUNT`; whole-body files read as their
body keypoints).
:func:`read_people` associates the people across views and over time
(:func:`fusepose.capture.association.associate_people`), and :func:`fuse_people` fuses one of them
(``person=N``) or each (``person="all"``).
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import replace
from os import PathLike
from pathlib import Path
from typing import Any

import torch

from fusepose.capture.association import PeopleDetections, associate_people
from fusepose.capture.checks import (
    cameras_named_by,
    check_pixel_coordinates,
    check_views_order,
)
from fusepose.capture.imu_step import reading_imu_once
from fusepose.capture.keypoints import LAYOUTS, LAYOUTS_BY_COUNT, body_part, resolve_layout
from fusepose.geometry.cameras import Camera
from fusepose.io.alphapose import RESULTS_FILE as ALPHAPOSE_RESULTS
from fusepose.io.alphapose import is_alphapose_image, looks_like_alphapose, read_alphapose
from fusepose.io.deeplabcut import canonical_names, read_deeplabcut_csv
from fusepose.io.easymocap import is_easymocap_annots, read_easymocap_annots
from fusepose.io.freemocap import is_freemocap_array, read_freemocap_npy
from fusepose.io.mmpose import layout_for, read_mmpose
from fusepose.io.people import PeopleFrames, camera_folders, read_openpose_people
from fusepose.io.yolo import is_yolo_labels, read_yolo_labels

#: The detection file formats :func:`read_views` reads.
INPUT_FORMATS = ("openpose", "mmpose", "deeplabcut", "alphapose", "easymocap", "freemocap", "yolo")
#: ``person="all"`` leaves out the tracks seen in fewer frames (a passer-by at an edge of the
#: view, or a ghost of the matching: too little to build a skeleton from).
MIN_TRACK_FRAMES = 10
#: The formats one source of which may hold several cameras (read as a list of views).
ALL_CAMERAS_FORMATS = ("freemocap", "yolo")


def detect_format(path: str | PathLike[str]) -> str:
    """The format of one camera's source (module docstring)."""
    path = Path(path)
    if path.suffix.lower() in (".csv", ".h5", ".hdf5"):
        return "deeplabcut"  # .h5 through h5py (fusepose.io.pandas_hdf) where installed
    if is_freemocap_array(path):
        return "freemocap"
    if path.is_dir():
        first = next((p for p in sorted(path.glob("*.json")) if p.is_file()), None)
        subs = sorted(p for p in path.iterdir() if p.is_dir())
        if first is None and is_yolo_labels(path):
            return "yolo"
        if first is None and subs:  # one folder per camera inside
            return detect_format(subs[0])
        if first is None:
            raise ValueError(f"keypoints folder {path} holds no .json files")
        if (path / ALPHAPOSE_RESULTS).is_file():  # AlphaPose's output folder
            return "alphapose"
        try:
            data = json.loads(first.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            return "openpose"  # its reader names the line
        if isinstance(data, dict) and "people" in data:
            return "openpose"
        if is_alphapose_image(data):
            return "alphapose"
        return "easymocap" if is_easymocap_annots(data) else "mmpose"
    if path.suffix.lower() == ".json":
        try:
            with path.open(encoding="utf-8", errors="replace") as f:
                head = f.read(65536)
        except OSError:
            return "mmpose"  # its reader names the problem
        return "alphapose" if looks_like_alphapose(head) else "mmpose"
    raise ValueError(
        f"{path}: cannot tell the detection format; give the format ({', '.join(INPUT_FORMATS)})"
    )


def camera_sources(sources: Sequence[str | PathLike[str]]) -> list[str | PathLike[str]]:
    """The per-camera sources: one folder holding no JSON file but one sub-folder per camera
    stands for its sub-folders (in their numbers' order,
    :func:`fusepose.io.people.camera_folders`), as in :func:`fusepose.capture.fuse_capture`."""
    if len(sources) == 1 and Path(sources[0]).is_dir():
        folder = Path(sources[0])
        subs = camera_folders(folder)
        if subs and not any(folder.glob("*.json")):
            return list(subs)
    return list(sources)


def read_views(
    sources: Sequence[str | PathLike[str]], input_format: str = "auto"
) -> list[PeopleFrames]:
    """One :class:`PeopleFrames` per camera, in the rig's order: one per source (one folder of
    camera sub-folders: :func:`camera_sources`), or each camera of a source that holds them all
    (:data:`ALL_CAMERAS_FORMATS`)."""
    sources = camera_sources(sources)
    if input_format not in ("auto", *INPUT_FORMATS):
        raise ValueError(
            f"input format must be 'auto' or one of {INPUT_FORMATS}, got {input_format!r}"
        )
    readers = {
        "openpose": read_openpose_people,
        "mmpose": read_mmpose,
        "deeplabcut": read_deeplabcut_csv,
        "alphapose": read_alphapose,
        "easymocap": read_easymocap_annots,
    }
    out = []
    for s in sources:
        fmt = detect_format(s) if input_format == "auto" else input_format
        if fmt in ALL_CAMERAS_FORMATS:
            if fmt == "freemocap":
                out.extend(read_freemocap_npy(s))
            else:  # x y keypoints told from x y visibility by fusepose's keypoint counts
                out.extend(read_yolo_labels(s, keypoint_counts=LAYOUTS_BY_COUNT))
        else:
            out.append(readers[fmt](s))
    return out


def in_pixels(view: PeopleFrames, camera: Camera) -> PeopleFrames:
    """``view`` in pixels: normalised coordinates (YOLO's) times ``camera``'s image size."""
    if not view.normalized:
        return view
    if camera.image_size is None:
        raise ValueError(
            f"{view.source}: the detections are normalised by the image size, and the rig gives "
            f"none for camera {camera.name!r} (its 'size'): add it to the rig file"
        )
    W, H = camera.image_size
    scale = torch.tensor([W, H, 1.0], dtype=torch.float64)
    people = [p * scale for p in view.people]
    return PeopleFrames(view.frames, people, view.keypoints, view.source)


def resolve_layout_of(
    views: Sequence[PeopleFrames], layout: str | Sequence[str] = "auto"
) -> tuple[tuple[str, ...], list[PeopleFrames]]:
    """The keypoint names of the views and the views cut to them (a whole-body file read with its
    body layout keeps its body keypoints, :func:`fusepose.capture.keypoints.body_part`)."""
    counts = {v.num_keypoints for v in views} - {None}
    if len(counts) > 1:
        raise ValueError(
            f"the cameras' files have different keypoint counts {sorted(counts)}: "
            f"{[(v.source, v.num_keypoints) for v in views]}"
        )
    K = counts.pop() if counts else None
    if isinstance(layout, str) and layout == "auto":
        stated = next((v.keypoints for v in views if v.keypoints is not None), None)
        if stated is not None:
            names = canonical_names(stated)
        elif K is None:
            raise ValueError("nobody was detected in any camera: no layout to read")
        elif K in LAYOUTS_BY_COUNT:  # BODY_25B or BODY_25: fuse_capture chooses
            names = LAYOUTS[LAYOUTS_BY_COUNT[K][0]]
        else:
            names = layout_for(K)
    else:
        names = resolve_layout(layout)
    if K is not None and K != len(names):
        if not body_part(K, names):
            raise ValueError(
                f"the files have {K} keypoints per person, the layout {len(names)}; "
                "give the detector's layout"
            )
        views = [
            PeopleFrames(v.frames, [p[:, : len(names)] for p in v.people], None, v.source)
            for v in views
        ]
    return names, list(views)


def read_people(
    rig_file: str | PathLike[str],
    sources: Sequence[str | PathLike[str]],
    layout: str | Sequence[str] = "auto",
    input_format: str = "auto",
    check_order: bool = True,
    rig_units: str = "auto",
    camera_offsets: str | Sequence[float] | None = None,
    **association: Any,
) -> PeopleDetections:
    """Read the cameras' sources and associate their people (see the module docstring);
    ``association`` goes to :func:`~fusepose.capture.association.associate_people`.

    ``check_order``: first verify that the sources are in the rig's camera order
    (:func:`fusepose.capture.checks.check_views_order`: the association needs it); a wrong
    order is a ValueError naming the order to give. ``rig_units``: as
    :func:`fusepose.capture.vision_inputs.read_rig`. ``camera_offsets``: cameras not started
    together (as :func:`fusepose.capture.fuse_capture` takes them): their whole frames are
    applied before the association, which matches a person's views at one moment
    (:func:`association_offsets`); the result's ``frame_offsets`` says which."""
    from fusepose.capture.vision_inputs import read_rig

    cameras = read_rig(rig_file, rig_units)
    views = read_views(sources, input_format)
    picks = cameras_named_by([c.name for c in cameras], [v.source for v in views])
    if picks is not None:  # some of the rig's cameras, named: fuse_capture picks them again
        cameras = [cameras[i] for i in picks]
    if len(views) != len(cameras):
        raise ValueError(
            f"{len(views)} detection sources for {len(cameras)} cameras in the rig; give one "
            "per camera, in the rig's order"
        )
    views = [in_pixels(v, c) for v, c in zip(views, cameras, strict=True)]
    names, views = resolve_layout_of(views, layout)
    every = [torch.cat([torch.zeros(0, 3), *(p.reshape(-1, 3) for p in v.people)]) for v in views]
    check_pixel_coordinates([v.source for v in views], every)
    conf = association.get("min_confidence", 0.3)
    if check_order:
        named = camera_sources(sources)
        if len(named) != len(views):  # a file of every camera: each view named by its source
            named = [v.source for v in views]
        check_views_order(cameras, named, views, conf)
    people = associate_people(views, cameras, names, **association)
    whole = association_offsets(people, cameras, camera_offsets, conf)
    if any(whole):  # camera v's frame f + whole[v] shows the moment of frame f
        pairs = zip(views, whole, strict=True)
        moved = [replace(v, frames=[f - d for f in v.frames]) for v, d in pairs]
        people = associate_people(moved, cameras, names, **association)
    people.frame_offsets = tuple(whole)
    return people


def association_offsets(
    people: PeopleDetections,
    cameras: Sequence[Camera],
    option: str | Sequence[float] | None,
    min_confidence: float = 0.3,
) -> list[int]:
    """The cameras' whole-frame offsets to apply before the association (``V`` ints): none for
    ``option`` None (``fuse_capture`` checks each person), the nearest whole frames of offsets
    given, or for ``"auto"`` those :func:`fusepose.capture.camera_sync.camera_offsets` finds
    from the person seen most in an association of the views as they are (a person walking a
    metre a second moves 3 cm a frame at 30 fps: across a few frames' offset the views still
    match, not exactly; the fractions and drift are left to ``fuse_capture``)."""
    from fusepose.capture.camera_sync import camera_offsets, search_reach
    from fusepose.capture.camera_sync import parse_camera_offsets as parse
    from fusepose.capture.vision_inputs import undistorted_detections

    parsed, V = parse(option), len(cameras)
    if isinstance(parsed, list):
        if len(parsed) != V:
            raise ValueError(f"camera_offsets: {len(parsed)} offsets for {V} cameras")
        return [math.floor(o + 0.5) for o in parsed]
    if parsed is None or people.num_tracks == 0:
        return [0] * V
    seen = people.keypoints_seen()  # (N,) keypoints seen over the capture
    det = people.person(int(seen.argmax()))
    uv, conf = undistorted_detections(det, cameras, min_confidence)
    reach = search_reach(det.points.shape[0])
    return [int(o) for o in camera_offsets(uv, conf, cameras, reach)[0].tolist()]


@reading_imu_once
def fuse_people(
    rig_file: str | PathLike[str],
    sources: Sequence[str | PathLike[str]],
    person: int | str = 0,
    layout: str | Sequence[str] = "auto",
    input_format: str = "auto",
    **fuse_options: Any,
) -> dict[int, Any]:
    """Fuse person ``person`` (``"all"``: each tracked person) of a capture's sources.

    ``fuse_options`` go to :func:`fusepose.capture.fuse_capture` (its ``min_confidence`` also to
    the association). Returns ``{person: CaptureResult}``; with ``"all"``, a person who cannot
    be fused (too little seen to build a skeleton) is left out with a warning naming why, and
    the tracks seen in fewer than :data:`MIN_TRACK_FRAMES` frames are not tried (a long capture's
    passers-by and ghosts: each would be a ``fuse_capture`` over the whole capture).
    """
    extra = (
        {"min_confidence": fuse_options["min_confidence"]}
        if ("min_confidence" in fuse_options)
        else {}
    )
    check = bool(fuse_options.get("check_order", True))
    units = fuse_options.get("rig_units", "auto")
    offsets = fuse_options.get("camera_offsets")
    people = read_people(rig_file, sources, layout, input_format, check, units, offsets, **extra)
    whole = list(people.frame_offsets)
    if any(whole):  # the rest (fractions, or "auto" to refine and follow a drift) per person
        fuse_options["camera_offsets"] = _rest_of(offsets, whole)
    if people.num_tracks == 0:
        raise ValueError("no person was seen by two cameras in any frame")
    short = []
    if person == "all":  # a track of a few frames is a passer-by or a ghost of the matching
        chosen = [n for n, t in enumerate(people.tracks) if len(t.rows) >= MIN_TRACK_FRAMES]
        short = [n for n in range(people.num_tracks) if n not in set(chosen)]
    else:
        try:
            chosen = [int(person)]
        except ValueError:
            raise ValueError(f"person must be a number or 'all', got {person!r}") from None
    fuse_options.pop("layout", None)
    if person != "all":
        return {n: _fused(rig_file, people, n, whole, fuse_options) for n in chosen}
    out, skipped = {}, []
    if short:
        skipped.append(
            f"{len(short)} seen in fewer than {MIN_TRACK_FRAMES} frames (people {_spans(short)})"
        )
    for n in chosen:  # one person seen too little (a bystander in two views) loses no other
        try:
            out[n] = _fused(rig_file, people, n, whole, fuse_options)
        except ValueError as e:
            skipped.append(f"person {n}: {e}")
            continue
        if fuse_options.get("world_up") == "auto":  # one world for all: the first person's up
            fuse_options["world_up"] = out[n].diagnostics["world_up"]["rig_up"]
    if not out:
        raise ValueError("no person could be fused: " + "; ".join(skipped))
    if skipped:
        left = people.num_tracks - len(out)
        warnings.warn(
            f"{left} of {people.num_tracks} people not fused: " + "; ".join(skipped),
            stacklevel=2,
        )
    return out


def _spans(numbers: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3-5, 9"``."""
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    return ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs)


def _rest_of(option: str | Sequence[float], whole: list[int]) -> str | list[float]:
    """What of ``option`` is left for ``fuse_capture`` once ``whole`` frames are applied."""
    from fusepose.capture.camera_sync import parse_camera_offsets

    parsed = parse_camera_offsets(option)
    if parsed == "auto":
        return "auto"
    return [round(o - w, 9) for o, w in zip(parsed, whole, strict=True)]


def _fused(rig_file, people: PeopleDetections, n: int, whole: list[int], options: dict) -> Any:
    """Person ``n`` through ``fuse_capture``; the offsets applied before the association go into
    ``diagnostics["camera_offsets"]`` (``before_association``, and added to ``offsets``)."""
    from fusepose.capture.pipeline import fuse_capture

    result = fuse_capture(rig_file, people.person(n), **options)
    if any(whole):
        report = result.diagnostics["camera_offsets"]
        rest = report.get("offsets")
        if isinstance(rest, list):
            total = [round(w + r, 3) for w, r in zip(whole, rest, strict=True)]
            report["offsets"] = (
                [int(t) for t in total] if total == [int(t) for t in total] else total
            )
        report["before_association"] = whole
    return result
