"""Timing helper shared by the benchmarks: medians after a warm-up (the machines are shared and noisy)."""

import time

import numpy as np


def times(fn, repeat: int) -> np.ndarray:
    """Wall times (repeat,) of `repeat` calls of fn() after one warm-up call (JIT, caches)."""
    fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return np.array(ts)


def median_time(fn, repeat: int) -> float:
    """Median wall time of `repeat` calls of fn() after one warm-up call (JIT, caches)."""
    return float(np.median(times(fn, repeat)))
