"""The optimiser's configuration (``config/optimization.yaml``): defaults, tooth ranges, chain, bounds,
and the optional ``limits`` on the work of one request (:class:`WorkLimits`)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from racecar_sim_ros.analysis.optimize.annealing import AnnealingOptions
from racecar_sim_ros.analysis.optimize.checks import check_bounds, check_names, check_teeth
from racecar_sim_ros.analysis.optimize.chain import ChainConstraint
from racecar_sim_ros.analysis.optimize.limits import WorkLimits
from racecar_sim_ros.analysis.optimize.task import (DEFAULT_BOUNDS, DEFAULT_CANDIDATES, DEFAULT_GRID, DEFAULT_TOL,
                                                    OptimizationError)
from racecar_sim_ros.model.params import ALL_SPECS, PAIR, ParameterError, config_path, read_config_yaml, to_si


@dataclass(frozen=True)
class OptimizationConfig:
    """Defaults of the optimiser (from ``config/optimization.yaml``); SI units."""

    bounds_i12: tuple[float, float] = DEFAULT_BOUNDS
    tolerance: float = DEFAULT_TOL
    grid_points: int = DEFAULT_GRID
    candidates: int = DEFAULT_CANDIDATES
    annealing: AnnealingOptions = AnnealingOptions()
    z1_range: tuple[int, int] = (10, 16)
    z2_range: tuple[int, int] = (36, 72)
    chain: ChainConstraint | None = None
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    parameter_sets: dict[str, tuple[str, ...]] = field(default_factory=dict)
    limits: WorkLimits = WorkLimits()
    source: str = "<defaults>"


def default_config_path() -> Path:
    """config/optimization.yaml (source tree or installed share/)."""
    return config_path("optimization.yaml")


def _cfg_num(src: str, key: str, v: Any, lo: float, hi: float, integer: bool = False) -> Any:
    ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi
    if integer:
        ok = ok and float(v).is_integer()
    if not ok:
        kind = "integer" if integer else "number"
        raise OptimizationError(f"{src}: {key} = {v!r}: allowed {kind} in [{lo:g}, {hi:g}]")
    return int(v) if integer else float(v)


def _only_keys(where: str, m: Mapping[str, Any], allowed: set[str]) -> None:
    bad = set(m) - allowed
    if bad:
        raise OptimizationError(f"{where}: unknown key(s) {sorted(bad)}; allowed: {sorted(allowed)}")


def _section(data: Mapping[str, Any], source: str, name: str, allowed: set[str]) -> Mapping[str, Any]:
    s = data.get(name) or {}
    if not isinstance(s, Mapping):
        raise OptimizationError(f"{source}: {name} must be a mapping")
    _only_keys(f"{source}: {name}", s, allowed)
    return s


def _gear_ratio(g: Mapping[str, Any], source: str) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    if "bounds" in g:
        kw["bounds_i12"] = check_bounds("i12", g["bounds"], f"{source}: gear_ratio.bounds")
    if "tolerance" in g:
        kw["tolerance"] = _cfg_num(source, "gear_ratio.tolerance", g["tolerance"], 1e-12, 1.0)
    if "grid_points" in g:
        kw["grid_points"] = _cfg_num(source, "gear_ratio.grid_points", g["grid_points"], 3, 100000, True)
    if "candidates" in g:
        kw["candidates"] = _cfg_num(source, "gear_ratio.candidates", g["candidates"], 1, 100, True)
    return kw


def _annealing(a: Mapping[str, Any], source: str) -> AnnealingOptions:
    try:
        return AnnealingOptions(**dict(a)).checked(1)
    except TypeError as e:
        raise OptimizationError(f"{source}: annealing: {e}") from None
    except OptimizationError as e:
        raise OptimizationError(f"{source}: {e}") from None


def _chain(ch: Any, source: str) -> ChainConstraint:
    """sprocket.chain: {pitch, centre_distance (one value or [min, max]), links, even_links, clearance} in m."""
    if not isinstance(ch, Mapping):
        raise OptimizationError(f"{source}: sprocket.chain must be a mapping or null")
    _only_keys(f"{source}: sprocket.chain", ch, {"pitch", "centre_distance", "links", "even_links", "clearance"})
    try:
        cd = ch["centre_distance"]
        cmin, cmax = (cd, cd) if isinstance(cd, (int, float)) else cd
        return ChainConstraint(pitch=ch["pitch"], centre_min=cmin, centre_max=cmax, links=ch.get("links"),
                               even_links=bool(ch.get("even_links", True)), clearance=ch.get("clearance", 0.0))
    except KeyError as e:
        raise OptimizationError(f"{source}: sprocket.chain: missing {e.args[0]!r} (metres)") from None
    except (TypeError, ValueError) as e:
        raise OptimizationError(f"{source}: sprocket.chain: {e}") from None


def _sprocket(s: Mapping[str, Any], source: str) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    if "z1" in s:
        kw["z1_range"] = check_teeth("z1", s["z1"])
    if "z2" in s:
        kw["z2_range"] = check_teeth("z2", s["z2"])
    if s.get("chain") is not None:
        kw["chain"] = _chain(s["chain"], source)
    return kw


def _parameter_bounds(pb: Any, source: str) -> dict[str, tuple[float, float]]:
    """parameters: name -> {lower, upper, unit} (unit default: the parameter's SI unit), as SI bounds."""
    if not isinstance(pb, Mapping):
        raise OptimizationError(f"{source}: parameters must be a mapping name -> {{lower, upper, unit}}")
    bounds: dict[str, tuple[float, float]] = {}
    for name, e in pb.items():
        check_names((name,))
        if not isinstance(e, Mapping) or not {"lower", "upper"} <= set(e) or set(e) - {"lower", "upper", "unit"}:
            raise OptimizationError(f"{source}: parameters.{name}: give {{lower, upper, unit}}, got {e!r}")
        key = "mu_s" if name == PAIR else name
        unit = e.get("unit", ALL_SPECS[key].unit)
        try:
            lo = to_si(key, float(e["lower"]), unit)
            hi = to_si(key, float(e["upper"]), unit)
        except ParameterError as err:
            raise OptimizationError(f"{source}: parameters.{name}: {err}") from None
        except (TypeError, ValueError):
            raise OptimizationError(f"{source}: parameters.{name}: lower/upper must be numbers, got {e!r}") from None
        bounds[name] = check_bounds(name, (lo, hi), f"{source}: parameters.{name}")
    return bounds


def _limits(lm: Mapping[str, Any], source: str) -> WorkLimits:
    """limits: {sprocket_pairs, simulations} (each optional; default: the constants of limits.py)."""
    return WorkLimits(**{k: _cfg_num(source, f"limits.{k}", v, 1, 1e9, True) for k, v in lm.items()})


def _parameter_sets(sets: Any, source: str) -> dict[str, tuple[str, ...]]:
    if not isinstance(sets, Mapping):
        raise OptimizationError(f"{source}: parameter_sets must be a mapping name -> [parameter, ...]")
    ps = {}
    for k, v in sets.items():
        if not isinstance(v, (list, tuple)):
            raise OptimizationError(f"{source}: parameter_sets.{k} must be a list of parameter names")
        ps[str(k)] = check_names(tuple(v))
    return ps


def config_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> OptimizationConfig:
    """Build an :class:`OptimizationConfig` from the YAML structure (see config/optimization.yaml).

    Raises :class:`OptimizationError` naming the source, the key, the value and what is allowed.
    """
    if not isinstance(data, Mapping):
        raise OptimizationError(f"{source}: top level must be a mapping")
    _only_keys(source, data, {"gear_ratio", "annealing", "sprocket", "parameters", "parameter_sets", "limits"})
    kw: dict[str, Any] = {"source": source}
    kw.update(_gear_ratio(_section(data, source, "gear_ratio", {"bounds", "tolerance", "grid_points", "candidates"}),
                          source))
    kw["annealing"] = _annealing(_section(data, source, "annealing",
                                          {f.name for f in dataclasses.fields(AnnealingOptions)}), source)
    kw.update(_sprocket(_section(data, source, "sprocket", {"z1", "z2", "chain"}), source))
    kw["bounds"] = _parameter_bounds(data.get("parameters") or {}, source)
    kw["parameter_sets"] = _parameter_sets(data.get("parameter_sets") or {}, source)
    kw["limits"] = _limits(_section(data, source, "limits", {"sprocket_pairs", "simulations"}), source)
    return OptimizationConfig(**kw)


def load_optimization_config(path: str | Path | None = None) -> OptimizationConfig:
    """Load the optimiser configuration (default: the shipped config/optimization.yaml)."""
    p = Path(path) if path is not None else default_config_path()
    data = read_config_yaml(p, OptimizationError, "optimisation config")
    return config_from_dict(data or {}, source=str(p))
