"""Integer sprocket pairs (:func:`optimize_sprockets`): every tooth pair of the ranges, the chain
constraint of :mod:`.chain`, the loss against the continuous optimum."""
from __future__ import annotations

import math
import time
from fractions import Fraction

import numpy as np

from racecar_sim_ros.analysis.optimize.chain import ChainConstraint
from racecar_sim_ros.analysis.optimize.checks import as_params, bound_side, check_bounds, check_teeth, check_tol
from racecar_sim_ros.analysis.optimize.limits import Cancel, WorkLimits
from racecar_sim_ros.analysis.optimize.objective import Objective, best_in_bounds
from racecar_sim_ros.analysis.optimize.results import ProgressCallback, SprocketPair, SprocketResult, SearchCancelled
from racecar_sim_ros.analysis.optimize.search import ScalarSearch, minimize_1d
from racecar_sim_ros.analysis.optimize.task import (DEFAULT_CANDIDATES, DEFAULT_GRID, DEFAULT_TOL, OptimizationError,
                                                    Task, make_task)
from racecar_sim_ros.model.params import Car, CarParams
from racecar_sim_ros.model.sim import DEFAULT_DT, MeasuredVoltage


Pair = tuple[int, int]
Fit = tuple[int, float] | None  # (links, centre distance in m) of the chain that fits, None without a chain


def _sprocket_tol(tol: float, lo: float, hi: float) -> float:
    """The tolerance of the continuous search (any finite > 0 when the bounds hold a single ratio)."""
    if hi > lo:
        return check_tol(tol, lo, hi)
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise OptimizationError(f"tolerance = {tol!r}: must be a finite number > 0")
    return tol


def _feasible(pairs: list[Pair], chain: ChainConstraint | None) -> tuple[list[Pair], dict[Pair, Fit]]:
    """The pairs the chain constraint allows (all without one) and each checked pair's fit."""
    if chain is None:
        return pairs, {}
    fits = {pr: chain.fit(*pr) for pr in pairs}
    return [pr for pr in pairs if fits[pr] is not None], fits


def _check_pair_count(lim: WorkLimits, z1: Pair, z2: Pair, n_bounds: int, n_feasible: int,
                      bounds: tuple[float, float] | None, chain: ChainConstraint | None) -> None:
    """Refuse more tooth pairs than ``lim`` allows (counted after the ratio bounds and the chain)."""
    n_all = (z1[1] - z1[0] + 1) * (z2[1] - z2[0] + 1)
    what = f"z1 {z1[0]}..{z1[1]} x z2 {z2[0]}..{z2[1]} = {n_all:,} pairs"
    if bounds is not None:
        what += f", {n_bounds:,} with a ratio within the bounds [{bounds[0]:g}, {bounds[1]:g}]"
    if chain is not None:
        what += f", {n_feasible:,} fitting the chain"
    lim.check_pairs(n_feasible, what, "narrow z1_min..z1_max or z2_min..z2_max, or the ratio bounds lower..upper"
                    " (each pair costs up to one simulation)")


def _no_pair_fits(obj: Objective, chain: ChainConstraint, z1: Pair, z2: Pair, pairs: list[Pair],
                  base: dict) -> SprocketResult:
    return SprocketResult(success=False, message=(
        f"no tooth pair of z1 in [{z1[0]}, {z1[1]}], z2 in [{z2[0]}, {z2[1]}] fits the chain constraint (pitch"
        f" {chain.pitch * 1e3:g} mm, centre distance [{chain.centre_min * 1e3:g}, {chain.centre_max * 1e3:g}] mm"
        + (f", {chain.links} links" if chain.links else "") + f"); {len(pairs)} pair(s) checked"),
        optimum=math.nan, objective=math.nan, evaluations=0, simulations=0, wall_time=time.perf_counter() - obj.t0,
        history=obj.history(), pairs_evaluated=len(pairs), **base)


def _evaluate_ratios(obj: Objective, ratios: np.ndarray, present: float, lo: float, hi: float, tol: float,
                     n_grid: int, candidates: int, chunk: int) -> tuple[ScalarSearch | None, bool]:
    """Every ratio (``chunk`` per batch), the present one, then the continuous optimum over [lo, hi]
    reusing those points; returns (continuous search or None, cancelled)."""
    cont = None
    try:
        obj.phase = "sprockets"
        obj.planned = ratios.size + n_grid + 8 * candidates
        for k in range(0, ratios.size, chunk):
            obj(ratios[k:k + chunk])
        obj([present])
        if hi - lo > tol:
            known = {k[0]: v for k, v in obj._cache.items()}
            cont = minimize_1d(obj, lo, hi, tol=tol, n_grid=n_grid, candidates=candidates, known=known)
    except SearchCancelled:
        return cont, True
    return cont, False


def _ranked_pairs(obj: Objective, tk: Task, feasible: list[Pair], fits: dict[Pair, Fit],
                  ratio_of: dict[Fraction, float], cf: float, top: int) -> tuple[list[tuple], list[SprocketPair]]:
    """(rows (f, z1, z2, fit) of the pairs that reached the target, best first, ties to the smaller
    z1; the ``top`` of them as :class:`SprocketPair` with the loss against ``cf``)."""
    fvals = {fr: obj._cache.get((x,), math.inf) for fr, x in ratio_of.items()}
    rows = []
    for z1, z2 in feasible:
        fv = fvals.get(Fraction(z2, z1), math.inf)
        if math.isfinite(fv):
            rows.append((fv, z1, z2, fits.get((z1, z2))))
    rows.sort(key=lambda r: (r[0], r[1], r[2]))
    nat = tk.natural
    out = [SprocketPair(z1, z2, z2 / z1, float(nat(fv)), float(fv - cf) if math.isfinite(cf) else math.nan,
                        None if fit is None else fit[0], None if fit is None else fit[1])
           for fv, z1, z2, fit in rows[:top]]
    return rows, out


def _sprocket_answer(obj: Objective, tk: Task, rows: list[tuple], out: list[SprocketPair], cancelled: bool,
                     n_feasible: int, cf: float, fields: dict) -> SprocketResult:
    """The result: the best pair, or ``success=False`` (cancelled, or no pair reached the target)."""
    lo, hi = fields["bounds"]
    if cancelled or not rows:
        msg = (obj.cancel_message() if cancelled else
               obj.failure_reason(lo, hi).replace(f"for any i12 in [{lo:g}, {hi:g}]",
                                                  f"for any of the {n_feasible} tooth pairs"))
        best = out[0] if out else None
        return SprocketResult(success=False, message=msg, optimum=best.ratio if best else math.nan,
                              objective=best.objective if best else math.nan, z1=best.z1 if best else 0,
                              z2=best.z2 if best else 0, **fields)
    fv, z1, z2, fit = rows[0]
    fp = obj._cache.get((fields["present"],), math.nan)
    gain = fp - fv if math.isfinite(fp) else math.nan
    r = SprocketResult(success=True, message="", optimum=z2 / z1, objective=float(tk.natural(fv)), z1=z1, z2=z2,
                       links=None if fit is None else fit[0], centre_distance=None if fit is None else fit[1],
                       loss=float(fv - cf) if math.isfinite(cf) else math.nan, gain=float(gain),
                       at_bound=bound_side(z2 / z1, lo, hi, fields["tol"]), **fields)
    r.message = r.summary()
    return r


def optimize_sprockets(params: CarParams | Car, task: str | Task = "time_to_speed", target: float | None = None, *,
                       z1_range: tuple[int, int], z2_range: tuple[int, int],
                       bounds: tuple[float, float] | None = None, chain: ChainConstraint | None = None,
                       tol: float = DEFAULT_TOL, supply: MeasuredVoltage | None = None, dt: float = DEFAULT_DT,
                       progress: ProgressCallback | None = None, n_grid: int = DEFAULT_GRID,
                       candidates: int = DEFAULT_CANDIDATES, top: int = 10, chunk: int = 64,
                       cancel: Cancel | None = None, limits: WorkLimits | None = None) -> SprocketResult:
    """Best integer tooth pair: every (z1, z2) in the ranges, each unique ratio z2/z1 simulated once.

    ``bounds`` optionally restricts the ratio; ``chain`` adds the chain / centre-distance
    constraint. The continuous optimum over the same ratio range (exact search, reusing the
    sprocket evaluations) gives each pair's loss. Ties (same objective) go to the smaller z1.
    ``cancel`` (callable or threading.Event) stops the search within one sub-batch.
    Raises :class:`OptimizationError` for an invalid request (also when no pair lies within the
    bounds, or more pairs than ``limits.sprocket_pairs`` remain after the bounds and the chain:
    refused before any simulation); no pair fitting the chain, none reaching the target, or a
    cancelled search gives ``success=False``.
    """
    tk = make_task(task, target)
    p = as_params(params)
    z1 = check_teeth("z1", z1_range)
    z2 = check_teeth("z2", z2_range)
    if chain is not None and not isinstance(chain, ChainConstraint):
        raise OptimizationError(f"chain must be a ChainConstraint or None, got {type(chain).__name__}")
    if isinstance(top, bool) or not isinstance(top, int) or top < 1:
        raise OptimizationError(f"top = {top!r}: allowed integer >= 1")
    pairs_all = [(a, b) for a in range(z1[0], z1[1] + 1) for b in range(z2[0], z2[1] + 1)]
    rmin, rmax = z2[0] / z1[1], z2[1] / z1[0]  # the smallest and largest pair ratio
    lo, hi = check_bounds("i12", bounds) if bounds is not None else (rmin, rmax)
    tol = _sprocket_tol(tol, lo, hi)
    obj = Objective(p, tk, ("i12",), supply, dt, progress, "sprocket", cancel)
    present = float(p.i12)
    pairs = [(a, b) for a, b in pairs_all if lo - 1e-12 <= b / a <= hi + 1e-12]
    if not pairs:
        raise OptimizationError(f"no tooth pair of z1 in [{z1[0]}, {z1[1]}], z2 in [{z2[0]}, {z2[1]}] has a ratio"
                                f" within the bounds [{lo:g}, {hi:g}] (pair ratios span [{rmin:.4g}, {rmax:.4g}])")
    feasible, fits = _feasible(pairs, chain)
    _check_pair_count(limits if limits is not None else WorkLimits(), z1, z2, len(pairs), len(feasible),
                      (lo, hi) if bounds is not None else None, chain)
    base = dict(task=tk.kind, target=tk.target, method="sprocket", objective_unit=tk.unit, parameter="i12",
                bounds=(lo, hi), tol=tol, present=present, sense=tk.sense, chain=chain)
    if not feasible:
        return _no_pair_fits(obj, chain, z1, z2, pairs, base)
    ratio_of: dict[Fraction, float] = {}
    for a, b in feasible:
        ratio_of.setdefault(Fraction(b, a), b / a)
    cont, cancelled = _evaluate_ratios(obj, np.array(sorted(ratio_of.values())), present, lo, hi, tol, n_grid,
                                       candidates, chunk)
    cx, cf = (cont.x, cont.f) if cont is not None and math.isfinite(cont.f) else best_in_bounds(obj, lo, hi)
    rows, out = _ranked_pairs(obj, tk, feasible, fits, ratio_of, cf, top)
    nat = tk.natural
    fp = obj._cache.get((present,), math.nan)
    fields = dict(evaluations=obj.evaluations, simulations=obj.simulations, wall_time=time.perf_counter() - obj.t0,
                  history=obj.history(), objective_at_present=float(nat(fp)) if math.isfinite(fp) else math.nan,
                  pairs_evaluated=len(feasible), ratios_evaluated=len(ratio_of), pairs=out,
                  continuous_optimum=cx, continuous_objective=float(nat(cf)) if math.isfinite(cf) else math.nan,
                  details={"pair_ratio_span": [rmin, rmax], "pairs_in_bounds": len(pairs),
                           "continuous_rounds": cont.rounds if cont else 0}, **base)
    r = _sprocket_answer(obj, tk, rows, out, cancelled, len(feasible), cf, fields)
    obj.done()
    return r
