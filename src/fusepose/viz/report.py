"""The report folder of an experiment: ``metrics.json``, the tables (Markdown, CSV), the figures
(PNG) and a ``README.md`` that shows them. Every file is written atomically (a temporary file in
the same folder, then :func:`os.replace`), so a reader never sees half a report file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from matplotlib.figure import Figure

from fusepose.evaluation import ExperimentResult, compute_metrics
from fusepose.viz.plots import (
    plot_bone_angles,
    plot_bone_lengths,
    plot_joint_improvements,
    plot_skeletons,
)
from fusepose.viz.tables import all_tables, method_label

#: Figure key -> (file name, the README's one-line explanation).
FIGURES = {
    "fig_improvement": (
        "joint_improvement.png",
        "Fig. 5 analogue: error reduction of each fusion against the AlgTri baseline per IMU-related "
        "joint, for the joints without an IMU ('Others') and overall. NaiveFuse cannot change "
        "'Others'; KineFuse does, through the fixed bone lengths.",
    ),
    "fig_angles": (
        "bone_angles.png",
        "Fig. 4 analogue: angles between the right forearm's bone vectors from vision (baseline), "
        "the IMU and the ground truth along one sequence; where angle(vision, IMU) exceeds the "
        "threshold (shaded) the fusions take the IMU.",
    ),
    "fig_skeletons": (
        "skeletons.png",
        "Fig. 6 analogue: the frames where the baseline errs most, each method (colour) drawn over "
        "the ground truth (grey) in two camera views; the baseline panel shows the 2D detections.",
    ),
    "fig_bone_lengths": (
        "bone_lengths.png",
        "Fig. 7 analogue: limb bone lengths along one sequence; the triangulated baseline stretches "
        "and shrinks from frame to frame, KineFuse keeps the subject's rest lengths.",
    ),
}


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, write: Callable[[object], None], binary: bool) -> Path:
    """Write ``path`` through ``write(file)`` into a temporary sibling, then rename it over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8"})) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write ``text`` (UTF-8) to ``path``."""
    return _atomic_write(Path(path), lambda f: f.write(text), binary=False)


def save_figure(fig: Figure, path: str | os.PathLike, dpi: int = 120) -> Path:
    """Atomically save ``fig`` as a PNG at ``path``."""
    return _atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=dpi), binary=True)


def json_ready(x: object) -> object:
    """``x`` with non-finite floats as None, so the JSON is strict (no ``NaN`` tokens)."""
    if isinstance(x, dict):
        return {str(k): json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _readme(result: ExperimentResult, metrics: dict, tables_md: str, figures: dict[str, str],
            skipped: dict[str, str]) -> str:
    lines = ["# FusePose experiment report", ""]
    lines.append(f"{result.describe()}, "
                 f"{result.skeleton.num_joints} joints, {len(result.imu_joints)} IMUs.")
    if result.info:
        lines += ["", "Run: " + ", ".join(f"{k} = {v}" for k, v in result.info.items()) + "."]
    if "baseline" in metrics:
        parts = [f"{method_label(m)} {metrics[m]['mpjpe_mm']:.1f} mm"
                 + (f" ({metrics[m]['improvement_pct']:+.1f} %)" if m != "baseline" else "")
                 for m in metrics["methods"] if m in metrics]
        lines += ["", "MPJPE: " + ", ".join(parts) + " (improvement over the baseline; the paper's "
                  "Total Capture figures are 5.4 %, 10.0 % and 13.1 %)."]
    lines += ["", "Machine-readable figures: [metrics.json](metrics.json); tables as CSV: "
              "[table1.csv](table1.csv), [table3.csv](table3.csv), [table5.csv](table5.csv), "
              "[summary.csv](summary.csv).", "", "## Tables", "", tables_md, "## Figures", ""]
    for key, fname in figures.items():
        caption = FIGURES[key][1]
        if key == "fig_skeletons" and not any(s.cameras for s in result.sequences):
            caption = caption.replace("in two camera views", "in two orthographic projections")
        lines += [caption, "", f"![{key}]({fname})", ""]
    for key, why in skipped.items():
        lines += [f"- {FIGURES[key][0]} not drawn: {why}"]
    return "\n".join(lines).rstrip() + "\n"


def write_report(
    result: ExperimentResult,
    out_dir: str | os.PathLike,
    extra: dict | None = None,
    *,
    metrics: dict | None = None,
) -> dict[str, Path]:
    """Write the report folder of ``result`` into ``out_dir`` (created if needed).

    Files: ``metrics.json`` (:func:`~fusepose.evaluation.compute_metrics` updated with ``extra``,
    strict JSON, NaN as null), ``tables.md``, ``summary.csv``, ``table1.csv``, ``table3.csv``,
    ``table5.csv``, the PNGs of :data:`FIGURES` and ``README.md``. A figure that does not apply (no
    baseline, no IMU on the right forearm...) is left out and the README says why. ``metrics``
    may pass the result's :func:`~fusepose.evaluation.compute_metrics` already computed.

    Returns:
        key -> path: ``metrics``, ``tables``, ``summary``, ``table1``, ``table3``, ``table5``,
        ``readme`` and the keys of :data:`FIGURES` that were drawn.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = dict(metrics) if metrics is not None else compute_metrics(result)
    if extra:
        metrics.update(extra)
    paths: dict[str, Path] = {}
    text = json.dumps(json_ready(metrics), indent=2, allow_nan=False) + "\n"
    paths["metrics"] = write_text(out / "metrics.json", text)
    tables = all_tables(metrics)
    tables_md = "\n".join(t.to_markdown() for t in tables.values())
    paths["tables"] = write_text(out / "tables.md", tables_md)
    for key, table in tables.items():
        paths[key] = write_text(out / f"{key}.csv", table.to_csv())
    makers: dict[str, Callable[[], Figure]] = {
        "fig_improvement": lambda: plot_joint_improvements(result, metrics),
        "fig_angles": lambda: plot_bone_angles(result),
        "fig_skeletons": lambda: plot_skeletons(result),
        "fig_bone_lengths": lambda: plot_bone_lengths(result),
    }
    drawn, skipped = {}, {}
    for key, make in makers.items():
        if "baseline" not in metrics:
            skipped[key] = "the result has no baseline"
            continue
        try:
            fig = make()
        except ValueError as err:  # e.g. the forearm carries no IMU in this result
            skipped[key] = str(err)
            continue
        paths[key] = save_figure(fig, out / FIGURES[key][0])
        drawn[key] = FIGURES[key][0]
    paths["readme"] = write_text(out / "README.md", _readme(result, metrics, tables_md, drawn, skipped))
    return paths
