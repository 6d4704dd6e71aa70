"""One BLAS thread per node process (no rclpy).

The graph's parallelism is its processes: on a machine with few cores, a numpy operation
that OpenBLAS spreads over every core only takes them from the other nodes, and its
threads spin while they wait. The simulator's camera render (matrix products over every
pixel's ray) took 0.27 s of CPU for 0.18 s of wall time per capture in the default mission
with the detector in the loop, 0.18 s of both on one thread; over 300 s of that mission
the simulator's CPU went from 136-149 to 97-98 ms per simulated second, its real-time
factor unchanged (5.8 / 5.4x against 5.6 / 5.3x: the render and the detector take turns).
"""
from __future__ import annotations

import os

# Set by the user, any of these chooses the thread count: it is then left alone.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_blas() -> bool:
    """Limit the BLAS libraries loaded in this process (numpy's OpenBLAS) to one thread,
    unless the environment sets a thread count; whether it limited them."""
    if any(os.environ.get(name) for name in BLAS_THREAD_VARIABLES):
        return False
    import numpy  # noqa: F401 - loads the BLAS library, so that there is one to limit
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    return True
