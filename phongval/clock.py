"""Where a run's seconds go: wall time accumulated per named stage, for fit.json's `timings.stages` and the stage
benchmark (benchmarks/bench_validate.py).

    with clock.stage("figures"):
        ...

The pipeline resets the clock at the start of each validation and reads it out at the end; any module may time
its own work under a stage name. Stages are exclusive: a stage timed inside another (figures inside pages) counts
for the inner one only, so the stages add up to the time they cover. A process runs one validation at a time, so
one clock per process suffices."""

from __future__ import annotations

import contextlib
import time

__all__ = ["STAGES", "stage", "reset", "seconds"]

# the stages the benchmark reports, in the order the pipeline runs them
STAGES = ("correspondence", "cast", "statistics", "optimum", "model choice", "posterior", "family", "analysis",
          "lobe view", "lighting error", "figures", "pages")

_totals: dict[str, float] = {}
_inner: list[float] = []  # per open stage, the seconds of the stages timed inside it


@contextlib.contextmanager
def stage(name: str):
    """Add the wall time of the block, less that of the stages timed inside it, to stage `name`."""
    t = time.perf_counter()
    _inner.append(0.0)
    try:
        yield
    finally:
        elapsed = time.perf_counter() - t
        inner = _inner.pop()
        _totals[name] = _totals.get(name, 0.0) + elapsed - inner
        if _inner:
            _inner[-1] += elapsed


def reset() -> None:
    _totals.clear()


def seconds() -> dict[str, float]:
    """{stage: seconds so far}, in STAGES' order and then any other stage timed."""
    order = [s for s in STAGES if s in _totals] + [s for s in _totals if s not in STAGES]
    return {s: _totals[s] for s in order}
