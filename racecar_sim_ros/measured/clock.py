"""A logger's clock as it behaves: which stamps of a series are in time order (no ROS).

A stamp is judged against the series so far (the newest kept stamp, ``last``): newer is kept,
equal is a duplicate, older is out of order (one stray stamp in the past costs that sample only).
A stamp far *ahead* (more than ``jump`` after ``last``) is not trusted on its own: a bit-flipped
or mis-set stamp would otherwise become the series' newest and throw away every good sample after
it. It is held until the next sample decides: one newer than it, and closer to it than it is to
``last``, confirms a sustained jump (a logger pause, a new time base: kept); one that continues
the old series makes it a lone outlier (``AHEAD``: rejected, counted alone). A stamp still held
when a stream's message ends waits for the next message (``HELD``); the last stamp of a file is
kept (nothing contradicts it; import-log's range checks judge it).
"""
from __future__ import annotations

import numpy as np

KEEP, OLDER, DUPLICATE, AHEAD, HELD = 0, 3, 4, 5, 6
#: a stamp is "far ahead" beyond max(AHEAD_MIN_S, AHEAD_PERIODS x the nominal sample period)
AHEAD_MIN_S = 1.0
AHEAD_PERIODS = 10.0


def ahead_threshold_s(period_s: float, min_s: float = AHEAD_MIN_S) -> float:
    """How far after the series a stamp is "far ahead" [s] (``period_s``: the nominal period, nan/0: unknown)."""
    return max(min_s, AHEAD_PERIODS * period_s) if period_s > 0 else min_s


def order_codes(t: np.ndarray, last, jump, final: bool = False) -> np.ndarray:
    """One code per stamp of ``t`` (ns or s, in the unit of ``last`` [None: no series yet] and
    ``jump`` [> 0]): KEEP, OLDER, DUPLICATE, AHEAD or HELD (at most the last undecided one; with
    ``final``, the end of a file, that one is kept)."""
    n = t.size
    codes = np.full(n, KEEP, dtype=np.int8)
    if n == 0:
        return codes
    lo = np.iinfo(np.int64).min if t.dtype.kind in "iu" else -np.inf
    prev = np.empty_like(t)
    prev[0] = last if last is not None else lo
    prev[1:] = np.maximum(np.maximum.accumulate(t)[:-1], prev[0])
    ahead = (t - prev > jump) & (prev != lo)
    if not ahead.any():
        codes[t < prev] = OLDER
        codes[t == prev] = DUPLICATE
        return codes
    return _sequential(t, last, jump, final, codes)


def _sequential(t: np.ndarray, last, jump, final: bool, codes: np.ndarray) -> np.ndarray:
    """:func:`order_codes` sample by sample (a message with a stamp far ahead: rare)."""
    held = None  # index of the stamp far ahead awaiting the next sample
    for k in range(t.size):
        x = t[k]
        if held is not None:
            p = t[held]
            if x > p and x - p <= p - last:  # the series continues after it: a sustained jump
                codes[held] = KEEP
                last, held = p, None
            elif x > last:  # the series continues before it: a lone outlier
                codes[held] = AHEAD
                held = None
            else:
                codes[k] = OLDER if x < last else DUPLICATE
                continue
        if last is not None and x - last > jump:
            held = k
            codes[k] = HELD
        elif last is None or x > last:
            last = x
        else:
            codes[k] = OLDER if x < last else DUPLICATE
    if held is not None and final:
        codes[held] = KEEP
    return codes


def series_order_codes(t_s: np.ndarray) -> np.ndarray:
    """:func:`order_codes` of a whole file's stamps [s] (its median step the nominal period)."""
    steps = np.diff(t_s)
    period = float(np.median(steps[steps > 0])) if (steps > 0).any() else 0.0
    return order_codes(t_s, None, ahead_threshold_s(period), final=True)
