"""Numerical core of racecar_sim_ros. Imports no ROS: usable from Python and the command line.

Main entry points: :func:`load_car`, :func:`simulate`, :func:`simulate_batch`, :class:`Event`.

The names below are loaded on first use (PEP 562), so ``from racecar_sim_ros.model.errors import
RacecarError`` (the recorder, the replay, the log readers) does not import numba and the compiled
model: about 0.6 s less start-up for every process that only reads and writes logs.
"""
from racecar_sim_ros.model.lazy import lazy_exports

_EXPORTS = {
    "racecar_sim_ros.model.params": ("Car", "CarParams", "ParameterError", "INPUTS", "PARAM_NAMES", "TABLE1",
                                     "load_car", "car_from_dict", "car_to_dict", "default_car_path"),
    "racecar_sim_ros.model.sim": ("BatchResult", "Event", "MeasuredVoltage", "SimResult", "SimulationError",
                                  "DEFAULT_DT", "energy_balance", "event_times", "gear_ratio_matrix", "simulate",
                                  "simulate_batch"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}
__all__ = sorted(_WHERE)
__getattr__ = lazy_exports(__name__, _WHERE)


def __dir__():
    return sorted(set(globals()) | set(_WHERE))
