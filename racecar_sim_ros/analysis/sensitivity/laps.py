"""The filtering process on lap outputs (issue 28): which inputs matter for the energy per lap
(or the lap time), and how precisely they must be known.

:func:`lap_model` is a :class:`~.models.FunctionModel` whose output is one run of laps per input
row (model/laps.py simulate_laps, a batch per evaluation), so :func:`~.screen.screen` and the
Monte Carlo run on it as on the straight-line events.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from racecar_sim_ros.analysis.sensitivity.models import FunctionModel
from racecar_sim_ros.model.laps import Driver, simulate_laps
from racecar_sim_ros.model.params import INPUTS, Car, input_vector_index
from racecar_sim_ros.model.track import Track

LAP_OUTPUTS = {"energy_per_lap": "J", "lap_time": "s"}


def lap_model(car: Car, track: Track, driver: Driver = Driver(), laps: int = 1, output: str = "energy_per_lap",
              inputs: Sequence[str] | None = None) -> FunctionModel:
    """The inputs' (default: all of :data:`INPUTS`) effect on the energy per lap (J) or the time of
    ``laps`` laps (s), with the car file's uncertainties."""
    if output not in LAP_OUTPUTS:
        raise ValueError(f"output = {output!r} is not allowed; allowed {', '.join(LAP_OUTPUTS)}")
    names = tuple(inputs) if inputs is not None else tuple(INPUTS)
    cols = [input_vector_index(n) for n in names]
    p0 = car.params.as_array()

    def f(X: np.ndarray) -> np.ndarray:
        P = np.repeat(p0[None, :], X.shape[0], axis=0)
        for j, c in enumerate(cols):
            for k in c:
                P[:, k] = X[:, j]
        res = simulate_laps(P, track, driver, None, laps)
        return res["energy"] / laps if output == "energy_per_lap" else res["time"]

    x0 = [car.params.get(n) for n in names]
    unc = [car.uncertainty.get(n, 0.0) for n in names]
    return FunctionModel(f, names, x0, unc, output_name=f"{output} ({track.name}, {driver.describe()})",
                         output_unit=LAP_OUTPUTS[output])
