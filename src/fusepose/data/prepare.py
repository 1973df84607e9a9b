"""``fusepose prepare``: a benchmark dataset converted once into a compact, verified cache.

Layout of the cache folder::

    fusepose-cache.json     manifest: dataset, options, one SHA-256 per finished sequence
    parts/<split>/<S>_<sequence>.npz   one sequence's annotations (while converting)
    annotations.npz         every split's annotations in one file, written last
    crops/<split>/<S>_<sequence>/<frame>_<camera>.jpg   with --crops

``annotations.npz`` holds, per split (``train_``/``test_`` prefixes): ``pose_gt (N, J, 3)`` mm,
``imu_rotations (N, 8, 4)``, ``rest_pose (N, J, 3)``, ``frame (N,)``, ``subject (N,)``,
``sequence (N,)``, and with crops ``projections (N, V, 3, 4)`` and ``crops (N, V)`` (paths
relative to the cache). Plain arrays only: it loads with ``allow_pickle=False``.

Resumable: each finished sequence's part file is written atomically and recorded with its
checksum; a rerun skips the sequences whose part verifies and redoes the others. Everything
written is read back and compared (arrays equal, JPEGs decodable at the crop size) before it is
recorded.
"""

from __future__ import annotations

import hashlib
import io
import json
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from fusepose.data.benchmark import BenchmarkSequence
from fusepose.io.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["MANIFEST", "prepare_dataset", "is_cache", "load_cache"]

MANIFEST = "fusepose-cache.json"
FORMAT = 1


def is_cache(root: str | PathLike[str] | None) -> bool:
    """Whether ``root`` is a folder written by :func:`prepare_dataset`."""
    return root is not None and (Path(root) / MANIFEST).is_file()


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _verify_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with np.load(path, allow_pickle=False) as back:
        for k, v in arrays.items():
            if k not in back or back[k].shape != v.shape or not np.array_equal(back[k], v):
                raise RuntimeError(f"{path}: verification failed for {k!r} (disk full?)")


def _units(dataset: str, root: Path, stride: int, splits: tuple[str, ...], align: str):
    """``[(split, key, loader)]``: every sequence to convert, loaded lazily."""
    from fusepose.data.protocols import HUMAN36M, TOTALCAPTURE

    if dataset == "totalcapture":
        from fusepose.data.totalcapture import TotalCaptureTree, load_sequence

        tree = TotalCaptureTree(root)
        protocol = TOTALCAPTURE.with_options(align=align)
        out = []
        for split, subjects, seqs, step in (
            ("train", TOTALCAPTURE.train_subjects, TOTALCAPTURE.train_sequences, stride),
            ("test", TOTALCAPTURE.test_subjects, TOTALCAPTURE.test_sequences, None),
        ):
            if split not in splits:
                continue
            for s in subjects:
                for q in seqs:
                    out.append(
                        (
                            split,
                            f"{s}_{q}",
                            lambda s=s, q=q, step=step: load_sequence(
                                tree, int(s[1:]), q, protocol=protocol, stride=step, rest="auto"
                            ),
                        )
                    )
        return out, tree
    if dataset == "human36m":
        from fusepose.data.human36m import load_split

        if align != "start":
            raise ValueError("--align applies to Total Capture only")
        out = []
        for split, subjects, step in (
            ("train", HUMAN36M.train_subjects, stride),
            ("test", HUMAN36M.test_subjects, None),
        ):
            if split not in splits:
                continue
            seqs, _ = load_split(root, subjects, HUMAN36M, stride=step)
            for seq in seqs:
                out.append((split, f"{seq.subject}_{seq.sequence}", lambda seq=seq: seq))
        return out, None
    raise ValueError(f"unknown dataset {dataset!r}; choose totalcapture or human36m")


def _crops(
    dataset, root, tree, seq: BenchmarkSequence, out: Path, rel: str, size: int, align: str
) -> tuple[np.ndarray, np.ndarray]:
    """Cut and verify the crops of ``seq``: ``(projections (N, V, 3, 4), paths (N, V))``; the
    boxes are the dataset's where it gives them (Human3.6M labels), else around the projected
    ground truth."""
    from fusepose.data.crops import cut_crop, encode_jpeg, gt_box, read_jpeg, tlbr_box, video_frames

    if dataset == "totalcapture":
        from fusepose.data.totalcapture import load_cameras

        cameras = load_cameras(tree)
    else:
        from fusepose.data.human36m import image_path

        cameras = seq.cameras
        if cameras is None:
            raise ValueError(
                "Human3.6M crops need the cameras of the learnable-triangulation labels"
            )
    N, V = len(seq.frames), len(cameras)
    proj = np.zeros((N, V, 3, 4), dtype=np.float32)
    paths = np.empty((N, V), dtype=object)

    def store(n: int, v: int, image: torch.Tensor, cam) -> None:
        given = seq.info.get("boxes")
        box = tlbr_box(given[n, v]) if given is not None else None
        crop, crop_cam = cut_crop(image, cam, box or gt_box(cam, seq.gt[n]), size)
        name = f"{rel}/{int(seq.frames[n]):06d}_{cam.name}.jpg"
        data = encode_jpeg(crop)
        atomic_write_bytes(out / name, data)
        back = read_jpeg(out / name)
        if tuple(back.shape) != (3, size, size):
            raise RuntimeError(f"{out / name}: verification failed (decoded {tuple(back.shape)})")
        proj[n, v] = crop_cam.projection_matrix().numpy()
        paths[n, v] = name

    for v, cam in enumerate(cameras):
        if dataset == "totalcapture":
            video = tree.video(int(seq.subject[1:]), seq.sequence, int(cam.name[3:]))
            frames = list(video_frames(video))
            shift = len(frames) - seq.info["gt_frames"] if align == "end" else 0
            for n, f in enumerate(seq.frames.tolist()):
                k = f + shift
                if not 0 <= k < len(frames):
                    raise ValueError(
                        f"{video}: has {len(frames)} frames, ground-truth frame {f} "
                        f"needs frame {k} (align={align})"
                    )
                store(n, v, frames[k], cam)
        else:
            for n, f in enumerate(seq.frames.tolist()):
                store(
                    n, v, read_jpeg(image_path(root, seq.subject, seq.sequence, cam.name, f)), cam
                )
    return proj, paths.astype(str)


def prepare_dataset(
    dataset: str,
    root: str | PathLike[str],
    out: str | PathLike[str],
    stride: int = 1,
    crops: bool = False,
    image_size: int = 256,
    splits: tuple[str, ...] = ("train", "test"),
    align: str = "start",
    console=None,
) -> Path:
    """Convert ``dataset`` under ``root`` into the cache folder ``out`` (module docstring).

    ``splits``: which of the protocol's splits to convert (``("test",)`` for evaluation only);
    ``align``: Total Capture's stream synchronisation (``"start"`` or ``"end"``, recorded).

    Returns:
        the path of ``annotations.npz``.
    """
    from rich.console import Console

    from fusepose.io.progress import item_progress

    root, out = Path(root), Path(out)
    if stride < 1:
        raise ValueError(f"--stride must be >= 1, got {stride}")
    bad = [x for x in splits if x not in ("train", "test")] or ([] if splits else ["(none)"])
    if bad:
        raise ValueError(f"splits must be among train, test; got {bad}")
    options = {
        "dataset": dataset,
        "stride": stride,
        "crops": crops,
        "image_size": image_size,
        "align": align,
        "splits": sorted(splits),
    }
    manifest_path = out / MANIFEST
    manifest = {"format": FORMAT, "options": options, "parts": {}, "complete": False}
    if manifest_path.is_file():
        old = json.loads(manifest_path.read_text())
        if old.get("options") != options:
            raise ValueError(
                f"{out} holds a cache made with other options {old.get('options')}; "
                "use another folder or the same options"
            )
        manifest["parts"] = old.get("parts", {})
    units, tree = _units(dataset, root, stride, splits, align)
    console = console or Console()
    progress = item_progress(console)
    with progress:
        task = progress.add_task(f"Preparing {dataset}", total=len(units), item="")
        for split, key, load in units:
            part = out / "parts" / split / f"{key}.npz"
            name = f"{split}/{key}"
            if (
                name in manifest["parts"]
                and part.is_file()
                and _sha(part) == manifest["parts"][name]
            ):
                progress.update(task, advance=1, item=f"{key} (done before)")
                continue
            seq = load()
            arrays = {
                "pose_gt": seq.gt.numpy().astype(np.float32),
                "imu_rotations": seq.imu_rotations.numpy().astype(np.float32),
                "rest_pose": seq.rest_pose.expand(len(seq.gt), -1, -1).numpy().astype(np.float32),
                "frame": seq.frames.numpy().astype(np.int64),
                "subject": np.array([seq.subject] * len(seq.gt)),
                "sequence": np.array([seq.sequence] * len(seq.gt)),
            }
            if crops:
                arrays["projections"], arrays["crops"] = _crops(
                    dataset,
                    root,
                    tree,
                    seq,
                    out,
                    f"crops/{split}/{key}",
                    image_size,
                    options["align"],
                )
            atomic_write_bytes(part, _npz_bytes(arrays))
            _verify_npz(part, arrays)
            manifest["parts"][name] = _sha(part)
            atomic_write_text(manifest_path, json.dumps(manifest, indent=1) + "\n")
            progress.update(task, advance=1, item=key)
    merged: dict[str, np.ndarray] = {}
    for split in splits:
        parts = [out / "parts" / split / f"{k}.npz" for s, k, _ in units if s == split]
        loaded = [dict(np.load(p, allow_pickle=False)) for p in parts]
        for k in loaded[0] if loaded else []:
            merged[f"{split}_{k}"] = np.concatenate([d[k] for d in loaded])
    path = out / "annotations.npz"
    atomic_write_bytes(path, _npz_bytes(merged))
    _verify_npz(path, merged)
    manifest["complete"] = True
    manifest["annotations"] = _sha(path)
    atomic_write_text(manifest_path, json.dumps(manifest, indent=1) + "\n")
    console.print(
        f"Cache written to [bold]{out}[/]: "
        + ", ".join(f"{s} {len(merged.get(f'{s}_frame', []))} frames" for s in ("train", "test"))
    )
    return path


def load_cache(root: str | PathLike[str]) -> dict[str, dict[str, np.ndarray]]:
    """The annotations of a finished cache: split -> name -> array (verified checksum)."""
    root = Path(root)
    manifest = json.loads((root / MANIFEST).read_text())
    path = root / "annotations.npz"
    if not manifest.get("complete") or not path.is_file():
        raise ValueError(f"{root}: the cache is unfinished; rerun fusepose prepare to complete it")
    if _sha(path) != manifest.get("annotations"):
        raise ValueError(f"{path}: checksum differs from the manifest (modified or damaged)")
    out: dict[str, dict[str, np.ndarray]] = {
        "train": {},
        "test": {},
        "options": manifest["options"],
    }
    with np.load(path, allow_pickle=False) as data:
        for k in data.files:
            split, name = k.split("_", 1)
            out[split][name] = data[k]
    return out
