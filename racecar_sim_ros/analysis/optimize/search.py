"""The exact bounded 1-D search (:func:`minimize_1d`) of any batched function; no simulation here."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping

import numpy as np

from racecar_sim_ros.analysis.optimize.task import DEFAULT_CANDIDATES, DEFAULT_GRID, DEFAULT_TOL, OptimizationError

MAX_ROUNDS = 200  # refinement rounds of minimize_1d (each asks for at most 2 probes per candidate)


@dataclass
class ScalarSearch:
    """Outcome of :func:`minimize_1d`: best x, f there, counts and the refined candidates."""

    x: float
    f: float
    evaluations: int
    rounds: int
    converged: bool
    bracket: tuple[float, float]
    candidates: list[tuple[float, float]]  # (x, f) of each refined local minimum, best first
    points: dict[float, float]  # every evaluated point


def _grid_minima(X: np.ndarray, F: np.ndarray) -> list[int]:
    """Indices of local minima of a sampled function (plateaus once), best first; inf ignored."""
    n = X.size
    idx = []
    for i in range(n):
        if not math.isfinite(F[i]):
            continue
        left = F[i - 1] if i > 0 else math.inf
        right = F[i + 1] if i < n - 1 else math.inf
        if F[i] <= left and F[i] <= right:
            if idx and idx[-1] == i - 1 and F[i] == F[i - 1]:
                continue  # same plateau
            idx.append(i)
    idx.sort(key=lambda i: (F[i], i))
    return idx


def _vertex(a: float, b: float, c: float, fa: float, fb: float, fc: float) -> float:
    """Abscissa of the vertex of the parabola through three points (nan if degenerate)."""
    p = (b - a) * (fb - fc)
    q = (b - c) * (fb - fa)
    den = 2.0 * (p - q)
    if den == 0.0 or not math.isfinite(den):
        return math.nan
    return b - ((b - a) * p - (b - c) * q) / den


class _Cand:
    """One bracket being refined: [lo, hi] holds its best point."""

    def __init__(self, lo: float, hi: float) -> None:
        self.lo = lo
        self.hi = hi
        self.done = False
        self.prev_width = math.inf
        self.last = "bisect"

    def bracket(self, pts: dict[float, float]) -> tuple[float, float, float, float, float, float]:
        xs = sorted(x for x in pts if self.lo <= x <= self.hi)
        fs = [pts[x] for x in xs]
        k = int(np.argmin(fs))
        a = xs[k - 1] if k > 0 else xs[k]
        c = xs[k + 1] if k < len(xs) - 1 else xs[k]
        return a, xs[k], c, pts[a], fs[k], pts[c]

    def propose(self, pts: dict[float, float], tol: float, lower: float, upper: float) -> list[float]:
        a, b, c, fa, fb, fc = self.bracket(pts)
        self.lo, self.hi = a, c
        w = c - a
        if w <= tol * (1 + 1e-9):
            self.done = True
            return []
        # a parabolic round that did not halve the bracket is followed by bisection
        bisect = self.last == "parabolic" and w > 0.5 * self.prev_width
        self.prev_width = w
        probes: list[float] = []
        if a == b or b == c:
            # best point at an end of the bracket (a bound, or next to an inf region): a probe just
            # inside (closes the bracket at once if the function rises there) and the midpoint
            s = 1.0 if a == b else -1.0
            far = c if a == b else a
            near = b + s * tol
            if (far - near) * s > 0:
                probes.append(near)
            probes.append(0.5 * (b + far))
            self.last = "bisect"
        else:
            u = _vertex(a, b, c, fa, fb, fc) if all(map(math.isfinite, (fa, fb, fc))) else math.nan
            if bisect or not (a < u < c):
                probes = [0.5 * (a + b), 0.5 * (b + c)]
                self.last = "bisect"
            else:
                d = u - b
                if abs(d) < 0.5 * tol:
                    # the vertex is (nearly) the best point: probe tol/2 either side to close the bracket
                    probes = [max(b - 0.5 * tol, 0.5 * (a + b)), min(b + 0.5 * tol, 0.5 * (b + c))]
                else:
                    g = u + d  # guard: mirror image of b across u, so that u ends up bracketed tightly
                    end = c if d > 0 else a
                    if not (a < g < c) or abs(g - u) > 0.5 * abs(end - u):
                        g = 0.5 * (u + end)
                    probes = [u, g]
                self.last = "parabolic"
        probes = [min(max(x, lower), upper) for x in probes]
        return [x for x in probes if x not in pts]


def _check_grid(n_grid: int, candidates: int) -> None:
    if isinstance(n_grid, bool) or not isinstance(n_grid, (int, np.integer)) or not 3 <= n_grid <= 100000:
        raise OptimizationError(f"grid points = {n_grid!r}: allowed integer in [3, 100000]")
    if isinstance(candidates, bool) or not isinstance(candidates, (int, np.integer)) or not 1 <= candidates <= 100:
        raise OptimizationError(f"candidates = {candidates!r}: allowed integer in [1, 100]")


def minimize_1d(fun: Callable[[np.ndarray], np.ndarray], lower: float, upper: float, *, tol: float = DEFAULT_TOL,
                n_grid: int = DEFAULT_GRID, candidates: int = DEFAULT_CANDIDATES,
                extra: Iterable[float] = (), known: Mapping[float, float] | None = None,
                max_rounds: int = MAX_ROUNDS) -> ScalarSearch:
    """Exact bounded minimisation of a batched function ``fun(xs: (n,)) -> (n,)`` on [lower, upper].

    1. ``n_grid`` equally spaced points (plus ``extra`` points, e.g. the present value) in one
       call of ``fun``; grid points within half a spacing of a ``known`` point are skipped.
    2. The ``candidates`` best local minima of the sampled function are refined together: each
       round asks ``fun`` once for all probes of all candidates (a parabolic vertex and a guard
       point, or two bisection points; one-sided brackets at a bound probe ``tol`` inside first).
    3. A candidate stops when the points next to its best one are at most ``tol`` apart, so its
       local minimum (or the edge of a jump or plateau) lies within ``tol`` of the reported x.

    Robust to kinks, jumps, plateaus and ``inf`` regions (no derivative is used; a step that does
    not halve the bracket is followed by bisection). A minimum narrower than the grid spacing can
    be missed; raise ``n_grid`` for such functions.
    """
    lower = float(lower)
    upper = float(upper)
    if not (math.isfinite(lower) and math.isfinite(upper)) or lower >= upper:
        raise OptimizationError(f"bounds ({lower!r}, {upper!r}): need finite lower < upper")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and 0 < tol < upper - lower):
        raise OptimizationError(f"tolerance = {tol!r}: allowed (0, {upper - lower:g})")
    _check_grid(n_grid, candidates)
    extra = [float(x) for x in extra]
    pts: dict[float, float] = {}
    if known:
        pts.update({float(x): (float(v) if math.isfinite(float(v)) else math.inf) for x, v in known.items()})
    calls = [0]

    def evaluate(xs: Iterable[float]) -> None:
        new = [x for x in dict.fromkeys(float(x) for x in xs) if x not in pts]
        if not new:
            return
        f = np.asarray(fun(np.array(new)), dtype=np.float64).reshape(-1)
        if f.shape[0] != len(new):
            raise OptimizationError(f"objective returned {f.shape[0]} values for {len(new)} points")
        f = np.where(np.isnan(f), np.inf, f)
        pts.update(zip(new, (float(v) for v in f)))
        calls[0] += len(new)

    grid = np.linspace(lower, upper, int(n_grid))
    h = (upper - lower) / (n_grid - 1)
    if pts:
        kx = np.array(sorted(pts))
        j = np.clip(np.searchsorted(kx, grid), 1, kx.size - 1) if kx.size > 1 else np.zeros(grid.size, int)
        near = np.minimum(np.abs(kx[j] - grid), np.abs(kx[np.maximum(j - 1, 0)] - grid))
        grid = grid[near > 0.5 * h]
    # planned evaluations (progress estimate): grid + ~4 rounds of 2 probes per candidate
    if hasattr(fun, "planned"):
        fun.planned = len(grid) + len(extra) + 8 * candidates
    if hasattr(fun, "phase"):
        fun.phase = "grid"
    evaluate(list(grid) + extra)
    inside = sorted(x for x in pts if lower <= x <= upper)
    X = np.array(inside)
    F = np.array([pts[x] for x in inside])
    if not np.any(np.isfinite(F)):
        return ScalarSearch(math.nan, math.inf, calls[0], 0, False, (lower, upper), [], pts)
    mins = _grid_minima(X, F)[:candidates]
    cands = [_Cand(float(X[max(i - 1, 0)]), float(X[min(i + 1, X.size - 1)])) for i in mins]
    if hasattr(fun, "phase"):
        fun.phase = "refine"
    rounds = 0
    while rounds < max_rounds:
        probes: list[float] = []
        for c in cands:
            if not c.done:
                probes += c.propose(pts, tol, lower, upper)
        if not probes:
            break
        rounds += 1
        evaluate(probes)
    results = []
    for c in cands:
        a, b, cc, fa, fb, fc = c.bracket(pts)
        results.append((b, fb, a, cc, c.done))
    results.sort(key=lambda r: (r[1], r[0]))
    b, fb, a, cc, done = results[0]
    return ScalarSearch(b, fb, calls[0], rounds, all(r[4] for r in results), (a, cc),
                        [(r[0], r[1]) for r in results], pts)


def planned_1d(n_grid: int, candidates: int, extra: int = 0, max_rounds: int = MAX_ROUNDS) -> int:
    """Most evaluations :func:`minimize_1d` can ask for: the grid, the extra points, 2 probes per
    candidate and round (raises OptimizationError for a bad grid or candidate count)."""
    _check_grid(n_grid, candidates)
    return int(n_grid) + int(extra) + 2 * int(candidates) * int(max_rounds)
