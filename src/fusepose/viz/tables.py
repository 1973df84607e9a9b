"""The paper's tables built from :func:`fusepose.evaluation.compute_metrics`.

- :func:`table1`: Table I, rows = methods, columns = the seen/unseen sequences that exist
  (``Seen W2``, ``Seen A3``, ``Seen FS3``, ``Unseen W2``...), and the average MPJPE.
- :func:`table3`: Table III, rows = joints, columns = methods, each fusion with its change against the
  baseline: ``23.1 (↓ 2.2)``, ``(-)`` when unchanged to 0.05 mm.
- :func:`table5`: Table V, rows = methods, columns = IMU-related joints / others / average, with changes.
- :func:`summary_table`: MPJPE, relative improvement over the baseline in % (the paper's 5.4 %,
  10.0 %, 13.1 %) and the bone-length standard deviation (the stretch KineFuse removes).

Each is a :class:`Table` rendered as Markdown (:meth:`Table.to_markdown`), CSV (:meth:`Table.to_csv`,
plain numbers, changes in their own columns) or a rich table for the terminal (:func:`rich_table`,
:func:`print_tables`).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from rich import box
from rich.console import Console
from rich.table import Table as RichTable

if TYPE_CHECKING:
    from fusepose.evaluation import ExperimentResult

#: Display names of the method keys of :data:`fusepose.evaluation.METHODS`.
METHOD_LABELS = {
    "baseline": "AlgTri (baseline)",
    "naivefuse": "NaiveFuse",
    "kinefuse": "KineFuse",
    "adadeepfuse": "AdaDeepFuse",
}

#: Display names of the joints of the presets (other names are shown as they are).
JOINT_LABELS = {
    "root": "Root", "belly": "Belly", "neck": "Neck", "nose": "Nose",
    "rhip": "Right Hip", "lhip": "Left Hip", "rsho": "Right Shoulder", "lsho": "Left Shoulder",
    "rkne": "Right Knee", "rank": "Right Ankle", "lkne": "Left Knee", "lank": "Left Ankle",
    "relb": "Right Elbow", "rwri": "Right Wrist", "lelb": "Left Elbow", "lwri": "Left Wrist",
    "Pelvis": "Pelvis", "Spine": "Spine", "Thorax": "Thorax", "Neck/Nose": "Neck/Nose",
    "Head": "Head", "RHip": "Right Hip", "LHip": "Left Hip", "RSho": "Right Shoulder",
    "LSho": "Left Shoulder", "RKnee": "Right Knee", "RAnk": "Right Ankle", "LKnee": "Left Knee",
    "LAnk": "Left Ankle", "RElb": "Right Elbow", "RWri": "Right Wrist", "LElb": "Left Elbow",
    "LWri": "Left Wrist",
}

#: Sequence kinds in the paper's column order (walking, acting, freestyle).
_KIND_ORDER = ("W", "A", "FS")

#: Below this change in mm a cell reads ``(-)``: equal at the table's 0.1 mm precision.
UNCHANGED_MM = 0.05


def method_label(key: str) -> str:
    """Display name of a method key (``"kinefuse"`` -> ``"KineFuse"``)."""
    return METHOD_LABELS.get(key, key)


def joint_label(name: str) -> str:
    """Display name of a joint (``"rkne"`` -> ``"Right Knee"``)."""
    return JOINT_LABELS.get(name, name)


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)


def format_mm(x: float | None) -> str:
    """``23.14 -> "23.1"``; missing or NaN -> ``"n/a"``."""
    return f"{x:.1f}" if _finite(x) else "n/a"


def format_change(delta: float | None) -> str:
    """A change against the baseline in mm: ``(↓ 2.2)``, ``(↑ 0.2)``, ``(-)`` below 0.05 mm."""
    if not _finite(delta):
        return ""
    if abs(delta) < UNCHANGED_MM:
        return "(-)"
    return f"({'↓' if delta < 0 else '↑'} {abs(delta):.1f})"


@dataclass
class Table:
    """A numeric table with optional per-cell changes against the baseline.

    Attributes:
        title: caption, e.g. ``"Table I: MPJPE (mm) per sequence"``.
        index_name: header of the row-label column.
        index: the R row labels.
        columns: the C column headers.
        values: ``R x C`` numbers in mm (or %), None where a figure does not exist.
        changes: optional ``R x C`` changes against the baseline, None where not applicable.
        unit: the unit of ``values`` (``"mm"`` or ``"%"``), for the CSV header.
        formats: optional per-column Python format specs (default ``".1f"``).
    """

    title: str
    index_name: str
    index: list[str]
    columns: list[str]
    values: list[list[float | None]]
    changes: list[list[float | None]] | None = None
    unit: str = "mm"
    formats: dict[str, str] = field(default_factory=dict)

    def cell(self, r: int, c: int) -> str:
        """The displayed text of cell ``(r, c)``: value, then its change when there is one."""
        v = self.values[r][c]
        spec = self.formats.get(self.columns[c], ".1f")
        text = format(v, spec) if _finite(v) else "n/a"
        if self.changes is not None:
            change = format_change(self.changes[r][c])
            if change:
                text = f"{text} {change}"
        return text

    def to_markdown(self) -> str:
        """GitHub Markdown: a bold title line and a pipe table (labels left, numbers right)."""
        lines = [f"**{self.title}**", ""]
        lines.append("| " + " | ".join([self.index_name, *self.columns]) + " |")
        lines.append("| " + " | ".join([":---"] + ["---:"] * len(self.columns)) + " |")
        for r, label in enumerate(self.index):
            cells = [self.cell(r, c) for c in range(len(self.columns))]
            lines.append("| " + " | ".join([label, *cells]) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """CSV with plain numbers (empty where missing) and a ``<column> change`` column per
        column that has changes."""
        with_change = [
            c for c in range(len(self.columns))
            if self.changes is not None and any(_finite(row[c]) for row in self.changes)
        ]
        unit = f" ({self.unit})" if self.unit else ""
        header = [self.index_name]
        for c, name in enumerate(self.columns):
            header.append(f"{name}{unit}")
            if c in with_change:
                header.append(f"{name} change{unit}")
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(header)
        for r, label in enumerate(self.index):
            row: list[str] = [label]
            for c in range(len(self.columns)):
                row.append(_csv_number(self.values[r][c]))
                if c in with_change:
                    row.append(_csv_number(self.changes[r][c]))  # type: ignore[index]
            writer.writerow(row)
        return buf.getvalue()


def _csv_number(x: float | None) -> str:
    return repr(round(float(x), 6)) if _finite(x) else ""


def _methods(metrics: dict) -> list[str]:
    return [m for m in metrics.get("methods", []) if m in metrics]


def _change(value: float | None, base: float | None, method: str) -> float | None:
    if method == "baseline" or not (_finite(value) and _finite(base)):
        return None
    return value - base  # type: ignore[operator]


def _sequence_key(name: str) -> tuple[int, str, float, str]:
    kind = name.rstrip("0123456789")
    number = name[len(kind):]
    rank = _KIND_ORDER.index(kind) if kind in _KIND_ORDER else len(_KIND_ORDER)
    return (rank, kind, float(number) if number else 0.0, name)


def table1(metrics: dict) -> Table:
    """Table I: MPJPE (mm) per seen/unseen sequence and the average, one row per method.

    Only the columns that exist in ``metrics`` appear; the average is ``mpjpe_mm`` over all test
    frames and joints.
    """
    methods = _methods(metrics)
    columns, keys = [], []
    for group in ("seen", "unseen"):
        names = {n for m in methods for n in metrics[m].get(group, {}) if n != "mean"}
        for name in sorted(names, key=_sequence_key):
            columns.append(f"{group.capitalize()} {name}")
            keys.append((group, name))
    columns.append("Average")
    values = [
        [metrics[m].get(g, {}).get(n) for g, n in keys] + [metrics[m]["mpjpe_mm"]] for m in methods
    ]
    return Table(
        title="Table I: MPJPE (mm) per test sequence, seen and unseen subjects",
        index_name="Method",
        index=[method_label(m) for m in methods],
        columns=columns,
        values=values,
    )


def table3(metrics: dict) -> Table:
    """Table III: per-joint error (mm) per method with the change against the baseline, and the
    average row (``mpjpe_mm``)."""
    methods = _methods(metrics)
    joints = list(metrics[methods[0]]["per_joint"]) if methods else []
    base = metrics.get("baseline")
    rows, changes = [], []
    for name in [*joints, None]:
        row, change = [], []
        for m in methods:
            v = metrics[m]["per_joint"].get(name) if name else metrics[m]["mpjpe_mm"]
            b = (base["per_joint"].get(name) if name else base["mpjpe_mm"]) if base else None
            row.append(v)
            change.append(_change(v, b, m))
        rows.append(row)
        changes.append(change)
    return Table(
        title="Table III: per-joint error (mm), change against the baseline in parentheses",
        index_name="Joint",
        index=[joint_label(j) for j in joints] + ["Average"],
        columns=[method_label(m) for m in methods],
        values=rows,
        changes=changes,
    )


def table5(metrics: dict) -> Table:
    """Table V: error (mm) of the IMU-related joints, the other (non-root) joints and all joints,
    one row per method, with the change against the baseline."""
    methods = _methods(metrics)
    keys = ("imu_related_mm", "others_mm", "mpjpe_mm")
    base = metrics.get("baseline")
    values = [[metrics[m][k] for k in keys] for m in methods]
    changes = [
        [_change(metrics[m][k], base[k] if base else None, m) for k in keys] for m in methods
    ]
    return Table(
        title="Table V: IMU-related joints (knees, ankles, elbows, wrists) vs others (mm)",
        index_name="Method",
        index=[method_label(m) for m in methods],
        columns=["IMU-related", "Others", "Average"],
        values=values,
        changes=changes,
    )


def summary_table(metrics: dict) -> Table:
    """MPJPE (mm), relative improvement over the baseline (%) and the mean over bones of the
    bone-length standard deviation over frames (mm; 0 for poses on a fixed skeleton)."""
    methods = _methods(metrics)
    values = [
        [
            metrics[m]["mpjpe_mm"],
            metrics[m].get("improvement_pct"),
            metrics[m].get("bone_length_std_mm"),
        ]
        for m in methods
    ]
    return Table(
        title="Summary: MPJPE, improvement over the baseline, bone-length consistency",
        index_name="Method",
        index=[method_label(m) for m in methods],
        columns=["MPJPE (mm)", "Improvement (%)", "Bone-length std (mm)"],
        values=values,
        unit="",
        formats={"Bone-length std (mm)": ".2f"},
    )


def all_tables(metrics: dict) -> dict[str, Table]:
    """``{"summary", "table1", "table3", "table5"}`` -> :class:`Table`, in report order."""
    return {
        "summary": summary_table(metrics),
        "table1": table1(metrics),
        "table3": table3(metrics),
        "table5": table5(metrics),
    }


def tables_markdown(metrics: dict) -> str:
    """All tables as one Markdown document (the report's ``tables.md``)."""
    return "\n".join(t.to_markdown() for t in all_tables(metrics).values())


def rich_table(table: Table) -> RichTable:
    """A rich table for the terminal: decreases in green, increases in red."""
    out = RichTable(title=table.title, title_justify="left", header_style="bold",
                    box=box.SIMPLE_HEAD)  # no vertical rules: Table III with 4 methods fits 80 columns
    words = [w for label in [table.index_name, *table.index] for w in label.split()]
    out.add_column(table.index_name, style="bold", min_width=max(map(len, words)))
    wide = len(table.columns) > 4  # Table I: "Unseen" over "FS3", so 7 columns fit 80
    for name in table.columns:
        out.add_column(name.replace(" ", "\n") if wide else name, justify="right",
                       min_width=max(len(w) for w in name.split()))
    for r, label in enumerate(table.index):
        cells = []
        for c in range(len(table.columns)):
            text = table.cell(r, c)
            if "↓" in text:
                text = text.replace("(", "[green](", 1) + "[/green]"
            elif "↑" in text:
                text = text.replace("(", "[red](", 1) + "[/red]"
            cells.append(text)
        before_average = r + 1 < len(table.index) and table.index[r + 1] == "Average"
        out.add_row(label, *cells, end_section=before_average)
    return out


def print_tables(
    metrics: dict, result: ExperimentResult | None = None, console: Console | None = None
) -> None:
    """Print the summary, Table I, Table III and Table V to ``console`` (stdout by default).

    ``result``, when given, adds a line on what was evaluated (sequences, frames, IMUs).
    """
    console = console or Console()
    if result is not None:
        console.print(f"Test split: {result.describe()}, "
                      f"{len(result.imu_joints)} IMUs; improvements are over the AlgTri baseline "
                      "(paper: NaiveFuse 5.4 %, KineFuse 10.0 %, AdaDeepFuse 13.1 %).\n")
    for table in all_tables(metrics).values():
        console.print(rich_table(table))
        console.print()
