"""The frame rate a capture's project folder states, so that ``fusepose fuse PROJECT`` needs no
``--fps`` where the recording tool wrote it down.

- **Pose2Sim** (:func:`pose2sim_frame_rate`): ``frame_rate`` of the ``[project]`` table of its
  ``Config.toml`` (a trial's over its batch session's, as Pose2Sim reads them), or for
  ``'auto'`` the rate of the videos in its ``videos/`` folder, read by PyAV (Pose2Sim's own
  fallback for images, 60, is a guess: ``--fps`` stays required there).
- **FreeMoCap** (:func:`freemocap_frame_rate`): the timestamps it writes of every camera's frames,
  a CSV under ``synchronized_videos/`` (``timestamps/unix_synced_timestamps.csv`` in earlier
  versions, ``<recording>_timestamps.csv`` in later ones, whose columns differ): each column
  naming a camera (``Cam0``, ``camera_1``...) is a camera's times, ``-1`` or empty where it has
  none; the rate is the inverse of the slope of a line through the times by row (each frame's
  jitter averaged out), in the unit the median step's size says (seconds, ms, us or ns: a frame
  lasts 1 ms to 1 s), from at least :data:`MIN_TIMESTAMPS` a camera. No timestamps there, or no
  camera column, leaves ``--fps`` required.

Cameras whose rates differ by more than :data:`RATE_TOLERANCE` (and, for timestamps, more than
their fits' noise) are an error: their frames are not one moment.
"""

from __future__ import annotations

import csv
import io
import math
from os import PathLike
from pathlib import Path

import numpy as np

from fusepose.io.errors import FormatError
from fusepose.io.text import read_text
from fusepose.io.toml import read_toml

__all__ = ["freemocap_frame_rate", "pose2sim_frame_rate", "project_frame_rate"]


#: The file names of videos looked for in a Pose2Sim project's ``videos/`` folder.
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".mts", ".m4v")
#: Cameras' video rates this far apart (relative) are an error: frames are not one moment.
RATE_TOLERANCE = 0.01


def pose2sim_frame_rate(trial: str | PathLike[str]) -> tuple[float | None, str] | None:
    """``(frames per second, where it comes from)`` of a Pose2Sim trial (module docstring); the
    rate is None where its ``Config.toml`` says ``'auto'`` and no video gives one (the text then
    says why); None when no ``Config.toml`` is there.

    Raises:
        FormatError: a ``frame_rate`` that is neither a positive number nor ``'auto'`` (its file
            and line), or a video PyAV cannot open.
        ValueError: the videos' rates differ.
    """
    trial = Path(trial)
    for config in (trial / "Config.toml", trial.parent / "Config.toml"):
        if not config.is_file():
            continue
        tables, lines = read_toml(config)
        rate = tables.get("project", {}).get("frame_rate")
        if rate is None:
            continue
        where = f"{config}:{lines.get('project.frame_rate', 1)}"
        if isinstance(rate, str) and rate.strip().lower() == "auto":
            return _video_rate(trial, where)
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0:
            raise FormatError(
                f"{where}: frame_rate must be a positive number or 'auto', got {rate!r}"
            )
        return float(rate), f"frame_rate {rate:g} of {config}"
    return None


def _video_rate(trial: Path, where: str) -> tuple[float | None, str]:
    videos = (
        sorted(p for p in (trial / "videos").glob("*") if p.suffix.lower() in VIDEO_SUFFIXES)
        if (trial / "videos").is_dir()
        else []
    )
    if not videos:
        return (
            None,
            f"{where}: frame_rate 'auto', and no video in {trial / 'videos'} to read it from",
        )
    try:
        import av
    except ModuleNotFoundError:
        return (
            None,
            f"{where}: frame_rate 'auto'; reading it from the videos needs PyAV "
            "(pip install 'fusepose[video]')",
        )
    rates = {}
    for video in videos:
        try:
            with av.open(str(video)) as container:
                stream = container.streams.video[0]
                rate = stream.average_rate or stream.guessed_rate
        except (av.error.FFmpegError, IndexError) as e:
            raise FormatError(f"{video}: cannot read its frame rate ({e})") from None
        if not rate:
            raise FormatError(f"{video}: the video states no frame rate")
        rates[video.name] = float(rate)
    first = _same_rates(rates, str(trial / "videos"))
    return first, f"frame_rate 'auto' ({where}): {first:g} fps of {', '.join(rates)}"


#: The fewest timestamps of a camera that give its frame rate.
MIN_TIMESTAMPS = 10
#: A step between two frames' timestamps, per unit: seconds, ms, us, ns (a frame lasts 1 ms-1 s).
_STEP_UNITS = ((1e-3, 1.0, 1.0), (1.0, 1e3, 1e-3), (1e3, 1e6, 1e-6), (1e6, 1e9, 1e-9))


def _same_rates(
    rates: dict[str, float], where: str, errors: dict[str, float] | None = None
) -> float:
    """The cameras' one rate; a FormatError where two differ by more than
    :data:`RATE_TOLERANCE` and (given the rates' standard ``errors``) three standard errors."""
    first = next(iter(rates))
    for name, r in rates.items():
        gap = abs(r - rates[first])
        noise = 3 * math.hypot(errors[name], errors[first]) if errors else 0.0
        if gap > RATE_TOLERANCE * rates[first] and gap > noise:
            raise FormatError(f"{where}: the cameras run at different rates {rates}")
    return float(np.median(list(rates.values())))


def freemocap_frame_rate(recording: str | PathLike[str]) -> tuple[float, str] | None:
    """``(frames per second, where it comes from)`` from a FreeMoCap recording's timestamps
    (module docstring); None where it has none this reads.

    Raises:
        FormatError: a timestamp cell that is not a number (file, line, column), or a camera
            whose steps give no frame rate.
        FormatError: also where the cameras' rates differ (beyond their timestamps' noise).
    """
    folder = Path(recording) / "synchronized_videos"
    files = sorted(folder.rglob("*timestamps*.csv")) if folder.is_dir() else []
    for path in files:
        rows = list(csv.reader(io.StringIO(read_text(path, "FreeMoCap timestamps"))))
        if not rows:
            continue
        cams = [k for k, name in enumerate(rows[0]) if "cam" in name.lower()]
        if not cams:
            continue
        rates, errors = {}, {}
        for k in cams:
            times = []
            for n, row in enumerate(rows[1:], start=2):
                cell = row[k].strip() if k < len(row) else ""
                try:
                    value = float(cell) if cell else math.nan
                except ValueError:
                    raise FormatError(f"{path}:{n}:{k + 1}: not a number: {cell!r}") from None
                times.append(math.nan if value == -1 else value)
            t = np.asarray(times, dtype=np.float64)
            rows_seen = np.flatnonzero(np.isfinite(t))
            if len(rows_seen) < MIN_TIMESTAMPS:
                raise FormatError(
                    f"{path}:1:{k + 1}: camera {rows[0][k]!r} has {len(rows_seen)} timestamps, "
                    f"too few for a frame rate (fewer than {MIN_TIMESTAMPS})"
                )
            steps = np.diff(t[rows_seen]) / np.diff(rows_seen)
            step = float(np.median(steps)) if steps.size else math.nan
            unit = next((u for lo, hi, u in _STEP_UNITS if lo <= step < hi), None)
            if unit is None:
                raise FormatError(
                    f"{path}:1:{k + 1}: camera {rows[0][k]!r}: its median step {step:g} gives "
                    "no frame rate (a frame of 1 ms to 1 s in s, ms, us or ns)"
                )
            # the line through the times by row: each frame's jitter averaged out
            since = t[rows_seen] - t[rows_seen[0]]
            slope, slope_error = math.nan, math.nan
            if np.isfinite(since).all() and np.abs(since).max() < 1e300:
                x = rows_seen.astype(np.float64) - rows_seen.mean()
                slope = float(np.sum(x * (since - since.mean())) / np.sum(x**2))
                off = since - since.mean() - slope * x
                slope_error = math.sqrt(np.sum(off**2) / max(len(x) - 2, 1) / np.sum(x**2))
            rate = 1.0 / (slope * unit) if slope else math.nan
            if not 1.0 <= rate <= 1000.0:
                raise FormatError(
                    f"{path}:1:{k + 1}: camera {rows[0][k]!r}: its times give {rate:g} frames a "
                    "second (out of order?)"
                )
            rates[rows[0][k].strip()] = rate
            errors[rows[0][k].strip()] = rate * slope_error / abs(slope)
        fps = _same_rates(rates, str(path), errors)
        return fps, f"the timestamps of {path} ({', '.join(rates)})"
    return None


def project_frame_rate(folder: str | PathLike[str]) -> tuple[float | None, str] | None:
    """What a Pose2Sim or FreeMoCap project states of its frame rate (module docstring):
    ``(fps or None, where it comes from or why none)``; None where it states nothing."""
    return pose2sim_frame_rate(folder) or freemocap_frame_rate(folder)
