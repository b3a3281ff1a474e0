"""Shared benchmark helpers: the --quick argument parser, median timings and the final JSON line."""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable, Sequence


def parse_args(
    description: str,
    argv: Sequence[str] | None = None,
    extra: Callable[[argparse.ArgumentParser], None] | None = None,
) -> argparse.Namespace:
    """Parse a benchmark's arguments: always ``--quick``, plus whatever `extra` adds.

    Args:
        description: what the benchmark measures (shown by --help).
        argv: arguments without the program name; None reads sys.argv.
        extra: adds benchmark-specific arguments to the parser.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument(
        "--quick", action="store_true", help="fewer repetitions, under a minute; same figures"
    )
    parser.add_argument(
        "--cores",
        type=int,
        default=1,
        help="pin the process to this many cores (0: leave the affinity alone)",
    )
    if extra is not None:
        extra(parser)
    return parser.parse_args(argv)


def pin_cores(cores: int) -> str:
    """Pin this process (and the threads it starts later, e.g. llvmpipe's) to the first `cores` cores.

    Targets are per core; call this before creating renderers. Returns a line saying what was done.
    """
    if cores <= 0 or not hasattr(os, "sched_setaffinity"):
        return f"{os.cpu_count()} cores (affinity untouched)"
    allowed = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, set(allowed[:cores]))
    return f"pinned to cores {sorted(os.sched_getaffinity(0))}"


def time_repeats(fn: Callable[[int], object], repeats: int) -> list[float]:
    """Seconds taken by ``fn(repeat)`` for repeat = 0..repeats-1 (perf_counter)."""
    seconds = []
    for repeat in range(repeats):
        start = time.perf_counter()
        fn(repeat)
        seconds.append(time.perf_counter() - start)
    return seconds


def median_rate(fn: Callable[[int], object], items: int, repeats: int) -> float:
    """Median items per second over repeats, where one call ``fn(repeat)`` processes `items` items."""
    return items / statistics.median(time_repeats(fn, repeats))


def report(name: str, figures: dict[str, float], units: dict[str, str]) -> None:
    """Print the benchmark's one final JSON line: ``{"bench", "figures", "units"}``.

    Raises:
        ValueError: a figure without a unit or a unit without a figure (names are contracts).
    """
    if set(figures) != set(units):
        raise ValueError(f"figures and units must name the same keys: {sorted(figures)} vs {sorted(units)}")
    sys.stdout.flush()
    print(json.dumps({"bench": name, "figures": figures, "units": units}), flush=True)


if __name__ == "__main__":  # `make bench` runs every bench/*.py; this one is a library, not a benchmark
    print("bench.common holds shared helpers; it measures nothing", file=sys.stderr)
