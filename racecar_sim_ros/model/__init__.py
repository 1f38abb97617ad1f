"""Numerical core of racecar_sim_ros. Imports no ROS: usable from Python and the command line.

Main entry points: :func:`load_car`, :func:`simulate`, :func:`simulate_batch`, :class:`Event`.
"""
from racecar_sim_ros.model.params import (Car, CarParams, ParameterError, INPUTS, PARAM_NAMES, TABLE1, load_car,  # noqa: F401
                     car_from_dict, car_to_dict, default_car_path)
from racecar_sim_ros.model.sim import (BatchResult, Event, MeasuredVoltage, SimResult, SimulationError, DEFAULT_DT,  # noqa: F401
                  energy_balance, event_times, gear_ratio_matrix, simulate, simulate_batch)
