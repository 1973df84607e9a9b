"""All five tables of the paper from a benchmark's metrics, and their report folder.

Tables I, III and V and the summary are :mod:`fusepose.viz.tables`'; this module adds
Table II (the screening-threshold sweep: rows = thresholds, columns = the baseline and the
fusions) and Table IV (the IMU sets: rows = sets, columns = methods, with the change against the
baseline), from the ``threshold_sweep`` and ``imu_sets`` entries of
:func:`fusepose.evaluation.benchmark.run_benchmark`'s metrics. :func:`write_benchmark_report`
writes ``metrics.json``, ``tables.md`` and one CSV per table, each atomically, after everything
has been rendered (an error leaves no file half-written).
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path

from rich.console import Console

from fusepose.io.atomic import atomic_write_text
from fusepose.viz.report import json_ready
from fusepose.viz.tables import (
    Table,
    method_label,
    rich_table,
    summary_table,
    table1,
    table3,
    table5,
)

__all__ = [
    "table2",
    "table4",
    "benchmark_tables",
    "print_benchmark_tables",
    "write_benchmark_report",
]

_SET_LABELS = {
    "limbs8": "8 IMUs (limbs)",
    "upper4": "4 IMUs (upper limbs)",
    "lower4": "4 IMUs (lower limbs)",
}


def table2(metrics: dict) -> Table:
    """Table II: MPJPE (mm) against the screening threshold (radians), one row per threshold."""
    sweep = metrics.get("threshold_sweep", {})
    methods = [
        m for m in ("baseline", "naivefuse", "kinefuse") if any(m in row for row in sweep.values())
    ]
    thresholds = sorted(sweep, key=float)
    return Table(
        title="Table II: MPJPE (mm) against the screening threshold (rad)",
        index_name="Threshold",
        index=thresholds,
        columns=[method_label(m) for m in methods],
        values=[[sweep[t].get(m) for m in methods] for t in thresholds],
    )


def table4(metrics: dict) -> Table:
    """Table IV: MPJPE (mm) per IMU set, with the change against the baseline."""
    sets = metrics.get("imu_sets", {})
    methods = [m for m in metrics.get("methods", []) if any(m in s for s in sets.values())]
    values, changes = [], []
    for spec in sets:
        base = sets[spec].get("baseline", {}).get("mpjpe_mm")
        row = [sets[spec].get(m, {}).get("mpjpe_mm") for m in methods]
        values.append(row)
        changes.append(
            [
                None if m == "baseline" or v is None or base is None else v - base
                for m, v in zip(methods, row, strict=True)
            ]
        )
    return Table(
        title="Table IV: MPJPE (mm) with fewer IMUs, change against the baseline in parentheses",
        index_name="IMU set",
        index=[_SET_LABELS.get(s, s) for s in sets],
        columns=[method_label(m) for m in methods],
        values=values,
        changes=changes,
    )


def benchmark_tables(metrics: dict) -> dict[str, Table]:
    """``summary``, ``table1`` ... ``table5`` -> :class:`~fusepose.viz.tables.Table`."""
    return {
        "summary": summary_table(metrics),
        "table1": table1(metrics),
        "table2": table2(metrics),
        "table3": table3(metrics),
        "table4": table4(metrics),
        "table5": table5(metrics),
    }


def print_benchmark_tables(metrics: dict, console: Console | None = None) -> None:
    """Print the summary and Tables I-V."""
    console = console or Console()
    info = metrics.get("info", {})
    if info:
        keys = (
            "dataset",
            "test_sequences",
            "test_frames",
            "imu_set",
            "threshold_rad",
            "bone_lengths",
            "align",
            "stride",
        )
        console.print(
            "Evaluated: " + ", ".join(f"{k} = {info[k]}" for k in keys if k in info) + "\n"
        )
    for table in benchmark_tables(metrics).values():
        console.print(rich_table(table))
        console.print()


def write_benchmark_report(metrics: dict, out_dir: str | PathLike[str]) -> dict[str, Path]:
    """Write ``metrics.json``, ``tables.md`` and ``<table>.csv`` into ``out_dir``.

    Every text is rendered before the first file is written, and each file is written
    atomically: on error ``out_dir`` holds no partial file.
    """
    tables = benchmark_tables(metrics)
    texts = {
        "metrics.json": json.dumps(json_ready(metrics), indent=2, allow_nan=False) + "\n",
        "tables.md": "\n".join(t.to_markdown() for t in tables.values()),
    }
    texts.update({f"{k}.csv": t.to_csv() for k, t in tables.items()})
    out = Path(out_dir)
    return {name: atomic_write_text(out / name, text) for name, text in texts.items()}
