"""Borrowed arrays (model/borrow.py): views without reference counts read and write their owner's
memory; tuples keep their scalars. The laps that run on them are checked against the kernel's in
test_laplanes.py and test_laps.py."""
from __future__ import annotations

import numpy as np
from numba import njit

from racecar_sim_ros.model.borrow import borrowed


@njit(cache=False)
def _write_through(a, t):
    b = borrowed(a)
    v = b[1:]  # a view of a borrowed array
    v[0] = 5.0
    tb = borrowed(t)
    tb[0][1] = 7.0
    return b.sum(), tb[1][2], tb[2]


def test_a_borrowed_array_and_its_views_are_the_owners_memory():
    a = np.ones(4)
    t = (np.zeros(3), np.arange(3.0), 42)
    total, x, k = _write_through(a, t)
    assert a.tolist() == [1.0, 5.0, 1.0, 1.0] and total == 8.0
    assert t[0].tolist() == [0.0, 7.0, 0.0] and x == 2.0 and k == 42


@njit(cache=False)
def _grid(A):
    B = borrowed(A)
    s = 0.0
    for i in range(B.shape[0]):
        row = B[i]
        row[:] = row * (i + 1)
        s += row.sum()
    return s


def test_rows_of_a_borrowed_matrix_keep_their_shape_and_strides():
    A = np.ones((3, 4))
    assert _grid(A) == 4.0 * (1 + 2 + 3)
    assert A[:, 0].tolist() == [1.0, 2.0, 3.0]
    F = np.asfortranarray(np.ones((3, 4)))  # (strides other than C order)
    assert _grid(F) == 24.0 and F[2].tolist() == [3.0] * 4
