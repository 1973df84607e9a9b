"""The terminal progress bar of the commands that work through a list of items (files, clips)."""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn


def item_progress(console: Console) -> Progress:
    """A bar showing a task's description, done/total, the ``item`` field and the elapsed time.

    Tasks must be added with an ``item`` field (``progress.add_task(desc, total=n, item="")``),
    updated to name the item at hand.
    """
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[item]}"),
        TimeElapsedColumn(),
        console=console,
    )
