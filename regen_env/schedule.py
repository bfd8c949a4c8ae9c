"""Rows of a parallel loop claimed from a shared counter (dynamic scheduling).

numba's ``prange`` under the OpenMP layer splits the rows in equal contiguous parts, one
per thread, before any runs (``numba.set_parallel_chunksize`` does not change that under
OpenMP: measured, docs/speed.md). A call then waits for the slower thread. On the 2-core
machines this project is measured on, the two threads often get unequal shares of the
CPU: in 256-car vector steps where each claimed its rows, one thread took 58 % of them.
So every parallel schedule of the physics runs one worker per thread, and each worker
claims the next ``chunk`` rows from an atomic counter until none are left. Which thread
runs a row does not change the row (each has its own output and work space), so results
are bit for bit those of a serial loop (``tests/test_schedule.py``).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from regen_env.jit import njit

CHUNK_ROWS = 8
"""Rows a worker claims at a time, for rows of one interval (vector steps, DP cells).
Measured on 256 cars (docs/speed.md): 8 and 16 balanced the threads alike; one row at a
time was slower than the static split in one run (neighbouring rows, written from both
threads, share cache lines); 32 gained nothing in a run where 8 and 16 gained 20 %."""


@intrinsic
def fetch_add(typingctx, counter, amount):  # type: ignore[no-untyped-def]  # noqa: ANN001, ANN201
    """Atomically add ``amount`` to ``counter[0]`` (int64) and return its value before."""
    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        arr_type = signature.args[0]
        arr = context.make_array(arr_type)(context, builder, args[0])
        zero = context.get_constant(types.intp, 0)
        ptr = cgutils.get_item_pointer(context, builder, arr_type, arr, [zero])
        # only the claim must be atomic: the rows' results are joined by the loop's end
        return builder.atomic_rmw("add", ptr, args[1], "monotonic")
    return types.int64(counter, types.int64), codegen


@njit(borrowed=True)
def claim(counter: np.ndarray, chunk: int, n: int) -> tuple[int, int]:
    """The next ``chunk`` rows of ``n`` as (first, one past the last); first >= n: none left."""
    first: int = fetch_add(counter, chunk)  # type: ignore[call-arg]  # numba typing
    return first, min(first + chunk, n)


CACHE_LINE_BYTES = 64
"""x86-64 and most ARM cores."""


def padded_row(n_used: int, item_bytes: int) -> int:
    """Length of a per-thread work row holding ``n_used`` items, then a cache line's gap.

    Two threads writing the same cache line, even different items of it, hand the line to
    each other at every write (false sharing): the DP's cells, each thread writing its own
    14-value observation row of one (2, 14) float32 array at every cell, took 17 % longer
    than with the rows apart (docs/speed.md). The gap keeps rows apart whatever the array's
    alignment.
    """
    per_line = CACHE_LINE_BYTES // item_bytes
    return -(-n_used // per_line) * per_line + per_line


def workers() -> tuple[int, np.ndarray]:
    """(threads to run, a fresh counter) for one parallel call."""
    return numba.get_num_threads(), np.zeros(1, np.int64)
