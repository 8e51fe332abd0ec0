"""One place to size the CPU thread pools of a worker process.

A job runs as one of several parallel processes, so both torch's intra-op pool and numba's
parallel kernels (COIN's GAT readout) must use the job's share of the cores: with numba's default of
one thread per core, two 2-thread jobs on 2 cores made COIN's update 2-5x slower.
"""
from __future__ import annotations


def set_threads(n: int) -> None:
    """Use `n` threads for torch and for numba's parallel kernels in this process."""
    import numba
    import torch

    n = max(1, int(n))
    # numba first: with its OpenMP threading layer, numba.set_num_threads resets torch's intra-op count
    # (torch.set_num_threads(1) then numba.set_num_threads(1) left torch at 2 threads on the 2-core machine)
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(n)
