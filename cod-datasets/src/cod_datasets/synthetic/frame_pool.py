"""Write the frames of a synthetic set in several processes.

Every frame is drawn from its own generator (``frame_rng(seed, index)``), so frames are
independent and the files are byte-identical whatever the number of workers: the worker count
is a speed setting, never part of the cache key. Workers are ``spawn``-ed (a fork of a parent
that already runs torch or OpenCV threads is unsafe) and each runs one thread.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable
from typing import TypeVar

Result = TypeVar("Result")


def _one_thread() -> None:
    import os

    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[name] = "1"
    import cv2

    cv2.setNumThreads(1)


def map_frames(
    job: Callable[[int], Result],
    indices: Iterable[int],
    *,
    workers: int = 1,
    on_frame: Callable[[int, int], None] | None = None,
) -> list[Result]:
    """``[job(i) for i in indices]``, in ``workers`` processes when ``workers > 1``.

    ``job`` must be picklable (a module-level function or a ``functools.partial`` of one).
    ``on_frame(done, total)`` is called in this process after each frame, in index order.
    A worker's exception is raised here, with its message.
    """
    indices = list(indices)
    total = len(indices)
    results: list[Result] = []
    if workers <= 1 or total < 2:
        for index in indices:
            results.append(job(index))
            if on_frame is not None:
                on_frame(len(results), total)
        return results
    context = multiprocessing.get_context("spawn")
    with context.Pool(min(workers, total), initializer=_one_thread) as pool:
        for result in pool.imap(job, indices, chunksize=1):
            results.append(result)
            if on_frame is not None:
                on_frame(len(results), total)
    return results
