"""The threads' shared counter (model/atomic.py): every fetch_add on numba's threads gets its own
value, none is lost."""
from __future__ import annotations

import numba
import numpy as np
import pytest
from numba import njit, prange

from racecar_sim_ros.model.atomic import fetch_add


@njit(parallel=True, cache=False)
def _take_all(counter, out, step):
    for k in prange(out.shape[0]):
        out[k] = fetch_add(counter, step)


def test_every_take_of_the_shared_counter_is_its_own():
    if numba.get_num_threads() < 2:
        pytest.skip("needs two of numba's threads")
    n = 200_000
    counter = np.zeros(1, dtype=np.int64)
    out = np.full(n, -1, dtype=np.int64)
    _take_all(counter, out, 1)
    assert counter[0] == n
    np.testing.assert_array_equal(np.sort(out), np.arange(n))  # (a plain += would lose and repeat takes)
    counter[0] = 10
    out2 = np.zeros(1000, dtype=np.int64)
    _take_all(counter, out2, 3)
    assert counter[0] == 10 + 3000 and set(out2) == set(range(10, 3010, 3))


def test_the_counter_refuses_what_is_not_an_int64_array():
    @njit(cache=False)
    def bad(c):
        return fetch_add(c, 1)
    with pytest.raises(numba.TypingError):
        bad(np.zeros(1))
