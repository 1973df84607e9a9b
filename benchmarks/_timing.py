"""Small timing helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable


def seconds_per_call(fn: Callable[[], object], min_time: float = 0.3, repeats: int = 5) -> float:
    """Median over ``repeats`` of the mean time of a call, each repeat running >= ``min_time``."""
    fn()
    n, start = 1, time.perf_counter()
    fn()
    once = max(time.perf_counter() - start, 1e-7)
    n = max(1, int(min_time / once))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        times.append((time.perf_counter() - start) / n)
    times.sort()
    return times[len(times) // 2]


def print_table(header: list[str], rows: list[list[str]]) -> None:
    """A Markdown table."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    print(line(header))
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in rows:
        print(line(r))


def cpu_seconds_per_call(fn, min_time: float = 0.3, repeats: int = 5) -> float:
    """Like ``_timing.seconds_per_call`` but in process CPU time: on a shared machine the time
    the process waits for a core is not counted (one thread: CPU time = time on one core)."""
    fn()
    start = time.process_time()
    n = 0
    while time.process_time() - start < 0.05:
        fn()
        n += 1
    per = (time.process_time() - start) / n
    n = max(1, int(min_time / max(per, 1e-7)))
    times = []
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(n):
            fn()
        times.append((time.process_time() - start) / n)
    return sorted(times)[len(times) // 2]
