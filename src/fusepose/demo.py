"""``fusepose demo``: the paper's experiment end to end on the built-in synthetic studio.

1. Build the studio (procedural subjects and performances, or real BVH clips as test
   performances): an 8-camera ring of which 4 views film the subject, simulated 2D detections,
   a simulated IMU suit read back through the real calibration path.
2. AlgTri baseline: confidence-weighted triangulation of the detections.
3. NaiveFuse and KineFuse on the test split; AdaDeepFuse (fusion-only) trained on the training
   split, when the models are installed.
4. Tables in the layout of the paper (I, III, V) on the console, and a report folder with the
   tables (Markdown, CSV), ``metrics.json`` and the plots.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import torch
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from fusepose.data.synthetic.studio import StudioConfig, build_studio, studio_size
from fusepose.evaluation import compute_metrics
from fusepose.experiment import evaluate_studio


@dataclass
class DemoOptions:
    """Options of :func:`run_demo` (the CLI flags)."""

    quick: bool = False
    seed: int = 0
    bvh: tuple[Path, ...] = ()
    out: Path = Path("fusepose-report")
    threshold: float = 0.25
    lengths: str = "estimated"
    adadeepfuse: bool = True
    bvh_height_mm: float | None = None
    bvh_headings: int = 4


def _progress(console: Console) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[item]}"), TimeElapsedColumn(), console=console, transient=False,
    )


def _load_clips(paths: tuple[Path, ...], height_mm: float | None):
    from fusepose.data import load_bvh

    return [
        load_bvh(p, "totalcapture16", subject=Path(p).stem, height_mm=height_mm) for p in paths
    ]


def run_demo(options: DemoOptions | None = None, console: Console | None = None) -> dict:
    """Run the demo; returns the metrics dict also written to ``<out>/metrics.json``."""
    opt = options or DemoOptions()
    console = console or Console()
    torch.manual_seed(opt.seed)
    # One heading is the file's own; several are spread over a quarter turn from a seeded start.
    headings = {"clip_headings": opt.bvh_headings}
    if opt.bvh_headings == 1:
        headings["clip_heading_deg"] = 0.0
    config = (StudioConfig.quick if opt.quick else StudioConfig)(seed=opt.seed, **headings)
    started = time.perf_counter()
    clips = _load_clips(opt.bvh, opt.bvh_height_mm) if opt.bvh else None
    with _progress(console) as progress:
        total = studio_size(config, clips)
        task = progress.add_task("Filming the studio", total=total, item="")
        studio = build_studio(
            config, clips, progress=lambda label: progress.update(task, advance=1, item=label)
        )
        fusion = None
        if opt.adadeepfuse:
            fusion = _train_adadeepfuse(studio, opt, progress)
        task = progress.add_task("Fusing the test split", total=1, item="")
        result = evaluate_studio(studio, opt.threshold, opt.lengths, fusion)
        progress.update(task, advance=1)
    result.info["seconds"] = round(time.perf_counter() - started, 1)
    result.info["preset"] = "quick" if opt.quick else "default"
    result.info["motion"] = "bvh: " + ", ".join(Path(p).name for p in opt.bvh) if opt.bvh else "procedural"
    if opt.bvh:
        result.info["clip_headings"] = config.clip_headings
    from fusepose.viz.report import write_report
    from fusepose.viz.tables import print_tables

    metrics = compute_metrics(result)
    print_tables(metrics, result, console)
    paths = write_report(result, opt.out, metrics=metrics)
    console.print(f"\nReport written to [bold]{opt.out}[/] ({len(paths)} files), in {result.info['seconds']} s.")
    return metrics


def _train_adadeepfuse(studio, opt: DemoOptions, progress: Progress):
    """Train fusion-only AdaDeepFuse on the studio's training split."""
    from fusepose.engine.studio_fusion import train_on_studio

    return train_on_studio(studio, seed=opt.seed, lengths=opt.lengths, progress=progress)
