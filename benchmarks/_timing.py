"""Small timing helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable


def seconds_per_call(
    fn: Callable[[], object],
    min_time: float = 0.3,
    repeats: int = 5,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Median over ``repeats`` of the mean time of a call on ``clock``, each repeat running
    >= ``min_time`` (the calls per repeat estimated over 0.05 s, enough for a coarse clock)."""
    fn()
    start, n = clock(), 0
    while n == 0 or clock() - start < 0.05:
        fn()
        n += 1
    per = max((clock() - start) / n, 1e-7)
    n = max(1, int(min_time / per))
    times = []
    for _ in range(repeats):
        start = clock()
        for _ in range(n):
            fn()
        times.append((clock() - start) / n)
    return sorted(times)[len(times) // 2]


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
    """:func:`seconds_per_call` in process CPU time: on a shared machine the time the process
    waits for a core is not counted (one thread: CPU time = time on one core)."""
    return seconds_per_call(fn, min_time, repeats, clock=time.process_time)
