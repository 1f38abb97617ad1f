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

from racecar_sim_ros.model.lazy import lazy_exports

#: where each public name lives; loaded on first use (PEP 562), so importing a light submodule
#: (``.settings``, ``.limits``) or building ``racecar_sim``'s parser does not load the kernels
_EXPORTS = {
    "compare": ("ComparisonRow", "PublishedComparison", "compare_published"),
    "limits": ("ScreenLimits", "load_screen_limits", "screen_limits"),
    "models": ("CarModel", "FunctionModel", "Model"),
    "montecarlo": ("MonteCarloInput", "MonteCarloResult", "jcgm_numerical_tolerance", "monte_carlo"),
    "morris": ("MorrisResult", "morris_screen"),
    "runs": ("crossing_interp",),
    "screen": ("Band", "InputResult", "ScreenResult", "screen"),
    "settings": ("OUTPUT_UNITS", "Budget", "OutputSpec", "SensitivityError"),
    "sobol": ("SobolResult", "sobol_indices", "sobol_runs"),
}
_WHERE = {name: f"{__name__}.{mod}" for mod, names in _EXPORTS.items() for name in names}
_WHERE.update(default_published_path="racecar_sim_ros.model.published", load_published="racecar_sim_ros.model.published")

__all__ = [
    "OUTPUT_UNITS", "PUBLISHED_A1_A2", "PUBLISHED_BAND_PCT", "PUBLISHED_KEPT", "Band", "Budget", "CarModel",
    "ComparisonRow", "FunctionModel", "InputResult", "Model", "MonteCarloInput", "MonteCarloResult",
    "MorrisResult", "OutputSpec", "PublishedComparison", "ScreenLimits", "ScreenResult", "SensitivityError",
    "SobolResult", "compare_published", "crossing_interp", "default_published_path", "jcgm_numerical_tolerance",
    "load_published", "load_screen_limits", "monte_carlo", "morris_screen", "screen", "screen_limits",
    "sobol_indices", "sobol_runs",
]


def _published_names(name: str):
    """The published Table A1/A2 (``PUBLISHED_A1_A2``), kept set (``PUBLISHED_KEPT``) and speed
    band in % (``PUBLISHED_BAND_PCT``), read from config/reference on first use."""
    from racecar_sim_ros.model import published as _published

    if name in ("PUBLISHED_A1_A2", "PUBLISHED_KEPT"):
        return getattr(_published, name)
    if name == "PUBLISHED_BAND_PCT":
        return _published.published_figures().band_pct
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: a public name of a submodule is imported on first use; the published figures are read then
__getattr__ = lazy_exports(__name__, _WHERE, fallback=_published_names)
