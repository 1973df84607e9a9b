"""Rank-0 metric sinks: a CSV file, TensorBoard when installed, and a rich progress bar."""

from __future__ import annotations

import csv
import warnings
from pathlib import Path
from typing import Any

CSV_FIELDS = ("step", "epoch", "lr", "loss", "loss_pose", "loss_params", "mpjpe", "samples_per_s")


class MetricLogger:
    """Appends rows to ``metrics.csv`` (and TensorBoard scalars when ``tensorboard`` is installed).

    Args:
        folder: the run's output folder.
        resume_step: on resume, rows after this step (written by the killed run after its last
            checkpoint) are dropped so the file reads as one uninterrupted run.
        enabled: False on ranks other than 0 (nothing is written).
        tensorboard: try TensorBoard (silently skipped when the package is missing).
    """

    def __init__(
        self, folder: Path, resume_step: int | None = None, enabled: bool = True,
        tensorboard: bool = True,
    ) -> None:
        self.enabled, self.path, self.tb = enabled, folder / "metrics.csv", None
        if not enabled:
            return
        if resume_step is not None and self.path.is_file():
            with open(self.path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= resume_step]
        else:
            rows = []
        with open(self.path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, CSV_FIELDS)
            writer.writeheader()
            writer.writerows(rows)
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                self.tb = None
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    self.tb = SummaryWriter(str(folder / "tensorboard"), purge_step=resume_step)

    def log(self, row: dict[str, Any]) -> None:
        """Write one row (keys from :data:`CSV_FIELDS`)."""
        if not self.enabled:
            return
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, CSV_FIELDS).writerow({k: row.get(k, "") for k in CSV_FIELDS})
        if self.tb is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, (int, float)):
                    self.tb.add_scalar(f"train/{k}", v, row["step"])

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


class Progress:
    """A rich progress bar showing loss and throughput (a no-op when disabled)."""

    def __init__(self, total: int, start: int, enabled: bool) -> None:
        self.bar = None
        if not enabled:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
        from rich.progress import Progress as RichProgress

        self.bar = RichProgress(
            TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
            TextColumn("{task.fields[info]}"), transient=False,
        )
        self.bar.start()
        self.task = self.bar.add_task("train", total=total, completed=start, info="")

    def update(self, step: int, info: str | None = None) -> None:
        if self.bar is not None:
            kwargs = {"info": info} if info is not None else {}
            self.bar.update(self.task, completed=step, **kwargs)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
