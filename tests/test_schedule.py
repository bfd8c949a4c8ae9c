"""Dynamic scheduling (regen_env.schedule): every row claimed once, results as a serial loop."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba import njit, prange

from regen_env import kernel as K
from regen_env.model import VehicleModel
from regen_env.params import get_preset
from regen_env.profiles import random_profile, random_profiles
from regen_env.schedule import CACHE_LINE_BYTES, claim, padded_row, workers


@njit
def _claims_serial(counter, chunk, n):  # noqa: ANN001, ANN202
    out = []
    first, last = claim(counter, chunk, n)
    while first < n:
        out.append((first, last))
        first, last = claim(counter, chunk, n)
    return out


@njit(parallel=True)
def _mark_parallel(hits, owner, threads, counter, chunk):  # noqa: ANN001, ANN202
    n = hits.size
    for w in prange(threads):
        first, last = claim(counter, chunk, n)
        while first < n:
            for i in range(first, last):
                hits[i] += 1
                owner[i] = w
            first, last = claim(counter, chunk, n)


@pytest.mark.parametrize(("n", "chunk"), [(1, 8), (7, 8), (8, 8), (19, 8), (5, 1)])
def test_claims_cover_the_rows_in_order_in_chunks(n, chunk) -> None:
    chunks = _claims_serial(np.zeros(1, np.int64), chunk, n)
    expected = [(s, min(s + chunk, n)) for s in range(0, n, chunk)]
    assert chunks == expected


@pytest.mark.parametrize(("n", "chunk"), [(1, 8), (63, 8), (1000, 8), (1000, 1), (257, 3)])
def test_parallel_workers_claim_every_row_exactly_once(n, chunk) -> None:
    threads = numba.get_num_threads()
    for _ in range(20):  # races, if any, show over repeated calls
        hits, owner = np.zeros(n, np.int64), np.full(n, -1, np.int64)
        _mark_parallel(hits, owner, threads, workers()[1], chunk)
        assert (hits == 1).all()
        assert owner.min() >= 0 and owner.max() < threads


def test_kernel_parallel_schedule_equals_the_serial_loop_bit_for_bit() -> None:
    # 100 cars (above PARALLEL_MIN_BATCH) on random profiles, emergency stops among them,
    # random commands under D = 3: kernel.simulate's claimed chunks against the serial loop.
    model = VehicleModel(get_preset("paper"), 225, 3)
    profiles = [*random_profiles(96, seed=21),
                *(random_profile(np.random.default_rng([4, i]), family="emergency")
                  for i in range(4))]
    n = len(profiles)
    assert n >= K.PARALLEL_MIN_BATCH
    width = max(p.t_s.size for p in profiles)
    batches = [model.new_batch(n, width) for _ in range(2)]
    for batch in batches:
        for i, p in enumerate(profiles):
            model.load(batch, i, p)
    rng = np.random.default_rng(5)
    for _ in range(30):
        command = rng.integers(0, 225, n)
        for b in batches:
            b.command[:] = command
        model.step(batches[0])  # the parallel schedule
        b = batches[1]
        K._simulate_serial(b.state, b.applied, b.command, b.params, b.profile, model.tables,
                           b.out, b.obs, None, None)
        for name in ("state", "applied", "out", "obs"):
            np.testing.assert_array_equal(getattr(batches[0], name), getattr(b, name))
    assert batches[0].state[:, K.S_DONE].any()  # cars stopped on the way


@pytest.mark.parametrize("item_bytes", [4, 8])
def test_padded_rows_leave_a_cache_line_between_threads(item_bytes) -> None:
    # Rows of padded_row items, whatever the array's alignment, never put two threads'
    # used items on one 64-byte line: a gap of at least a line after each row's items.
    for n_used in range(1, 200):
        row = padded_row(n_used, item_bytes)
        assert row * item_bytes % CACHE_LINE_BYTES == 0
        assert (row - n_used) * item_bytes >= CACHE_LINE_BYTES
        assert (row - n_used) * item_bytes < 2 * CACHE_LINE_BYTES  # no more than needed
