"""One request as the ROS service asks it (:class:`OptimizeRequest`), answered without raising."""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from racecar_sim_ros.analysis.optimize.chain import ChainConstraint
from racecar_sim_ros.analysis.optimize.config import OptimizationConfig, load_optimization_config
from racecar_sim_ros.analysis.optimize.gear_ratio import optimize_gear_ratio
from racecar_sim_ros.analysis.optimize.limits import Cancel
from racecar_sim_ros.analysis.optimize.results import History, OptimizationResult, ProgressCallback, SprocketResult
from racecar_sim_ros.analysis.optimize.sprockets import optimize_sprockets
from racecar_sim_ros.analysis.optimize.task import TASKS, OptimizationError
from racecar_sim_ros.model.params import Car, CarParams, ParameterError
from racecar_sim_ros.model.sim import DEFAULT_DT, MeasuredVoltage, SimulationError


@dataclass
class OptimizeRequest:
    """A gear-ratio query (the fields of racecar_sim_interfaces/srv/OptimizeGearRatio, SI).

    Zero / empty fields take the configuration's defaults: ``target`` 0 -> the task default,
    ``lower``/``upper`` 0 -> ``gear_ratio.bounds``, ``tolerance`` 0 -> the method default,
    tooth ranges 0 -> ``sprocket.z1``/``z2``.
    """

    task: str = "time_to_speed"
    target: float = 0.0
    lower: float = 0.0
    upper: float = 0.0
    method: str = "exact"
    z1_min: int = 0
    z1_max: int = 0
    z2_min: int = 0
    z2_max: int = 0
    seed: int = 0
    tolerance: float = 0.0
    chain: ChainConstraint | None = None


def run_request(req: OptimizeRequest, params: CarParams | Car, *, supply: MeasuredVoltage | None = None,
                progress: ProgressCallback | None = None, config: OptimizationConfig | None = None,
                dt: float = DEFAULT_DT, cancel: Cancel | None = None) -> OptimizationResult | SprocketResult:
    """Answer one request; invalid input (also a request over the configuration's ``limits``)
    becomes ``success=False`` with the reason (never raises :class:`OptimizationError`,
    :class:`ParameterError` or :class:`SimulationError`). ``cancel`` (a callable returning True,
    or a threading.Event: e.g. set when the client has gone) stops the search within one
    sub-batch of simulations: ``success=False``, message starting with "cancelled"."""
    t0 = time.perf_counter()
    try:
        cfg = config if config is not None else load_optimization_config()
        method = req.method or "exact"
        target = None if not req.target else req.target
        if (req.lower == 0) != (req.upper == 0):
            raise OptimizationError(f"bounds ({req.lower!r}, {req.upper!r}): give both (0, 0 = default"
                                    f" {cfg.bounds_i12[0]:g}..{cfg.bounds_i12[1]:g}) or neither")
        bounds = cfg.bounds_i12 if req.lower == 0 and req.upper == 0 else (req.lower, req.upper)
        tol = cfg.tolerance if not req.tolerance else req.tolerance
        if method == "sprocket":
            z1 = cfg.z1_range if (req.z1_min, req.z1_max) == (0, 0) else (req.z1_min, req.z1_max)
            z2 = cfg.z2_range if (req.z2_min, req.z2_max) == (0, 0) else (req.z2_min, req.z2_max)
            given = not (req.lower == 0 and req.upper == 0)
            return optimize_sprockets(params, req.task, target, z1_range=z1, z2_range=z2,
                                      bounds=bounds if given else None,
                                      chain=req.chain if req.chain is not None else cfg.chain, tol=tol,
                                      supply=supply, dt=dt, progress=progress, n_grid=cfg.grid_points,
                                      candidates=cfg.candidates, cancel=cancel, limits=cfg.limits)
        ann = dataclasses.replace(cfg.annealing, seed=req.seed)
        if ann.x0 is not None and not min(bounds) <= float(ann.x0) <= max(bounds):
            ann = dataclasses.replace(ann, x0=0.5 * (bounds[0] + bounds[1]))  # configured start outside the bounds
        return optimize_gear_ratio(params, req.task, target, bounds, method, tol=tol, supply=supply, dt=dt,
                                   progress=progress, n_grid=cfg.grid_points, candidates=cfg.candidates,
                                   annealing=ann, cancel=cancel, limits=cfg.limits)
    except (OptimizationError, ParameterError, SimulationError) as e:
        unit = TASKS.get(req.task, ("", "", ""))[1]
        present = params.params.i12 if isinstance(params, Car) else getattr(params, "i12", math.nan)
        return OptimizationResult(success=False, message=str(e), task=str(req.task), target=float(req.target),
                                  present=float(present),
                                  method=str(req.method), optimum=math.nan, objective=math.nan, objective_unit=unit,
                                  evaluations=0, simulations=0, wall_time=time.perf_counter() - t0,
                                  history=History(("i12",), np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), []))
