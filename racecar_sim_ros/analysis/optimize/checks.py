"""Checks of the request fields shared by the methods: car, parameter names, bounds, tolerance,
tooth ranges; and where a point lies against its bounds."""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from racecar_sim_ros.analysis.optimize.task import TEETH_RANGE, OptimizationError
from racecar_sim_ros.model.params import ALL_SPECS, IDX, PAIR, PARAM_NAMES, Car, CarParams, ParameterError


def as_params(params: CarParams | Car) -> CarParams:
    if isinstance(params, Car):
        return params.params
    if not isinstance(params, CarParams):
        raise OptimizationError(f"params must be a CarParams or Car, got {type(params).__name__}")
    return params


def check_names(names: Sequence[str]) -> tuple[str, ...]:
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    if not names:
        raise OptimizationError("parameters: empty list; give at least one of " + ", ".join(PARAM_NAMES + (PAIR,)))
    bad = [n for n in names if n not in IDX and n != PAIR]
    if bad:
        raise OptimizationError(f"parameters: unknown name(s) {bad}; known: {', '.join(PARAM_NAMES + (PAIR,))}")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise OptimizationError(f"parameters: {dup} given more than once")
    if PAIR in names and ("mu_s" in names or "mu_c" in names):
        raise OptimizationError(f"parameters: {PAIR} moves mu_s and mu_c together; do not also give mu_s or mu_c")
    return names


def check_bounds(name: str, bounds: Any, field_name: str = "bounds") -> tuple[float, float]:
    try:
        lo, hi = bounds
        lo = float(lo)
        hi = float(hi)
    except (TypeError, ValueError):
        raise OptimizationError(f"{field_name} of {name}: {bounds!r} is not a pair (lower, upper) of numbers") from None
    spec = ALL_SPECS["mu_s" if name == PAIR else name]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise OptimizationError(f"{field_name} of {name}: ({lo!r}, {hi!r}) must be finite; allowed range {spec.allowed()}")
    if name == "i12" and (lo <= 0 or hi <= 0):
        raise OptimizationError(f"{field_name} of i12: ({lo!r}, {hi!r}) must be > 0; allowed range {spec.allowed()}")
    if lo > hi:
        raise OptimizationError(f"{field_name} of {name}: lower {lo!r} > upper {hi!r} (reversed); give (lower, upper)"
                                f" with lower < upper within {spec.allowed()}")
    if lo == hi:
        raise OptimizationError(f"{field_name} of {name}: lower = upper = {lo!r}; the interval must not be empty")
    for v, which in ((lo, "lower"), (hi, "upper")):
        try:
            spec.check(v)
        except ParameterError:
            raise OptimizationError(f"{field_name} of {name}: {which} {v!r} {spec.unit} outside the allowed range"
                                    f" {spec.allowed()}") from None
    return lo, hi


def check_tol(tol: Any, lo: float, hi: float) -> float:
    if isinstance(tol, bool) or not isinstance(tol, (int, float)) or not math.isfinite(tol) or tol <= 0:
        raise OptimizationError(f"tolerance = {tol!r}: must be a finite number > 0 (and below the bound width {hi - lo:g})")
    if tol >= hi - lo:
        raise OptimizationError(f"tolerance = {tol!r}: must be below the bound width {hi - lo:g}")
    return float(tol)


def check_teeth(name: str, rng: Any) -> tuple[int, int]:
    try:
        a, b = rng
    except (TypeError, ValueError):
        raise OptimizationError(f"{name} range {rng!r}: give (min, max) tooth counts") from None
    for v, w in ((a, "min"), (b, "max")):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) and not (isinstance(v, float) and v.is_integer()):
            raise OptimizationError(f"{name}_{w} = {v!r}: tooth counts are integers in [{TEETH_RANGE[0]}, {TEETH_RANGE[1]}]")
        if not TEETH_RANGE[0] <= int(v) <= TEETH_RANGE[1]:
            raise OptimizationError(f"{name}_{w} = {v!r}: allowed [{TEETH_RANGE[0]}, {TEETH_RANGE[1]}] teeth")
    a, b = int(a), int(b)
    if a > b:
        raise OptimizationError(f"{name} range [{a}, {b}] is empty ({name}_min > {name}_max)")
    return a, b


def bound_side(x: float, lo: float, hi: float, tol: float) -> str:
    """"lower" / "upper" when x lies within ``tol`` of that bound, else ""."""
    if x - lo <= tol:
        return "lower"
    if hi - x <= tol:
        return "upper"
    return ""
