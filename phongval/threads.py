"""Both cores for phongval's loop kernels, without numba's parallel compilation.

A numba kernel written with `parallel=True` compiles about twice as slowly as the same loop compiled serially
(numba's parfor passes and the threaded lowering): the caster's and the statistics' were most of the ~36 s a fresh
clone's first `phongval validate` spent compiling. Those kernels are compiled serially and `nogil` instead, over
a range [lo, hi) of their outer loop, and `over_range` runs the range in chunks on a pool of
numba.get_num_threads() threads (NUMBA_NUM_THREADS, or numba.set_num_threads, sets it; 1 runs in the caller).
A kernel called from one of the pool's own threads runs in that thread: no nesting, no deadlock.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numba as nb
import numpy as np

__all__ = ["over_range"]

CHUNKS_PER_THREAD = 4  # several chunks per thread: uneven ones (rays that miss, pixels without samples) even out
MIN_CHUNK = 64  # outer iterations below which a chunk is not worth a hand-off to the pool (~50 us)

_lock = threading.Lock()
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_inside = threading.local()


def _executor(threads: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size != threads:
            if _pool is not None:
                _pool.shutdown(wait=True)
            _pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="phongval",
                                       initializer=lambda: setattr(_inside, "pool", True))
            _pool_size = threads
        return _pool


def over_range(kernel, n: int, *args, min_chunk: int = MIN_CHUNK) -> None:
    """kernel(*args, lo, hi) for [0, n) split into chunks over the threads; the kernel must be compiled `nogil`
    and write disjoint outputs for disjoint ranges. min_chunk: the fewest outer iterations worth a chunk (a loop
    whose iterations are heavy, such as one Chebyshev node of the statistics, sets 1)."""
    n = int(n)
    threads = nb.get_num_threads()
    parts = min(threads * CHUNKS_PER_THREAD, n // max(1, min_chunk))
    if threads <= 1 or parts <= 1 or getattr(_inside, "pool", False):
        if n > 0:
            kernel(*args, 0, n)
        return
    bounds = np.linspace(0, n, parts + 1).astype(np.int64)
    pool = _executor(threads)
    futures = [pool.submit(kernel, *args, int(bounds[k]), int(bounds[k + 1])) for k in range(parts)]
    for f in futures:
        f.result()  # re-raises a kernel's exception here
