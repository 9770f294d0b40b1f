"""Thread pools, set once per process for torch and for numpy's BLAS (threadpoolctl).

Unbounded BLAS threads made frame loading about 4x dearer in CPU time on two cores, so every
engine process (and every DataLoader worker) limits both pools.
"""

from __future__ import annotations

import os

import torch

__all__ = ["set_thread_pools"]

_limiter = None  # keeps the threadpoolctl limit alive for the process


def set_thread_pools(threads: int) -> None:
    """Use ``threads`` threads in torch (intra-op) and in every BLAS/OpenMP pool numpy loaded."""
    global _limiter
    threads = max(1, int(threads))
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)  # for libraries loaded later and for child processes
    torch.set_num_threads(threads)
    from threadpoolctl import threadpool_limits

    _limiter = threadpool_limits(limits=threads)
