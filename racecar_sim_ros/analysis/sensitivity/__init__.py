"""The filtering process (Section 4 of Szántó, Ádámkó, Sziki, Appl. Sci. 2025, 15, 6889) and beyond.

Specification: docs/model.md, "The filtering process". SI units inside; every quantity
carries its unit in its name or docstring. No ROS. One module per method:

* :mod:`.screen` -- :func:`screen`, the one-at-a-time screen: Tables A1/A2 (Figures 7, 8), the
  ranking, the kept set, the Gaussian Delta y and speed band (Figure 6), a nonlinearity flag;
* :mod:`.montecarlo` -- :func:`monte_carlo`, JCGM 101 propagation compared with the linear result;
* :mod:`.morris`, :mod:`.sobol` -- :func:`morris_screen`, :func:`sobol_indices`: global screens
  with SALib that show interactions the one-at-a-time screen cannot see;
* :mod:`.compare` -- :func:`compare_published`: our Tables A1/A2 against the published ones
  (Spearman rank correlation, kept-set overlap; ``racecar_sim compare-published`` prints it);
* :mod:`.models` -- the :class:`Model` interface, :class:`CarModel` (the simulated car, also in
  the measured-voltage case), :class:`FunctionModel` (an analytic function, for checking the
  methods); :mod:`.runs` what a worker runs; :mod:`.settings` :class:`OutputSpec`,
  :class:`Budget`, :class:`SensitivityError`; :mod:`.results` the CSV/JSON writing; :mod:`.limits`
  the work limits of a request (config/sensitivity.yaml).

The output y (:class:`OutputSpec`): ``speed_at_t_star`` (default; speed at the moment t* at which
the nominal run completes the event, e.g. reaches 40 km/h), ``event_time``, ``speed_at_distance``
or ``energy`` (E_cons until the event is complete). Studies too big for one machine run their
batches through an :mod:`executor <racecar_sim_ros.analysis.executor>` (local, or Dask).
"""
from __future__ import annotations

from racecar_sim_ros.analysis.sensitivity.compare import ComparisonRow, PublishedComparison, compare_published
from racecar_sim_ros.analysis.sensitivity.limits import ScreenLimits, load_screen_limits, screen_limits
from racecar_sim_ros.analysis.sensitivity.models import CarModel, FunctionModel, Model
from racecar_sim_ros.analysis.sensitivity.montecarlo import (MonteCarloInput, MonteCarloResult,
                                                             jcgm_numerical_tolerance, monte_carlo)
from racecar_sim_ros.analysis.sensitivity.morris import MorrisResult, morris_screen
from racecar_sim_ros.analysis.sensitivity.runs import crossing_interp
from racecar_sim_ros.analysis.sensitivity.screen import Band, InputResult, ScreenResult, screen
from racecar_sim_ros.analysis.sensitivity.settings import OUTPUT_UNITS, Budget, OutputSpec, SensitivityError
from racecar_sim_ros.analysis.sensitivity.sobol import SobolResult, sobol_indices, sobol_runs
from racecar_sim_ros.model import published as _published
from racecar_sim_ros.model.published import default_published_path, load_published

__all__ = [
    "OUTPUT_UNITS", "PUBLISHED_A1_A2", "PUBLISHED_BAND_PCT", "PUBLISHED_KEPT", "Band", "Budget", "CarModel",
    "ComparisonRow", "FunctionModel", "InputResult", "Model", "MonteCarloInput", "MonteCarloResult",
    "MorrisResult", "OutputSpec", "PublishedComparison", "ScreenLimits", "ScreenResult", "SensitivityError",
    "SobolResult", "compare_published", "crossing_interp", "default_published_path", "jcgm_numerical_tolerance",
    "load_published", "load_screen_limits", "monte_carlo", "morris_screen", "screen", "screen_limits",
    "sobol_indices", "sobol_runs",
]


def __getattr__(name: str):
    """The published Table A1/A2 (``PUBLISHED_A1_A2``), kept set (``PUBLISHED_KEPT``) and speed
    band in % (``PUBLISHED_BAND_PCT``), read from config/reference on first use."""
    if name in ("PUBLISHED_A1_A2", "PUBLISHED_KEPT"):
        return getattr(_published, name)
    if name == "PUBLISHED_BAND_PCT":
        return _published.published_figures().band_pct
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
