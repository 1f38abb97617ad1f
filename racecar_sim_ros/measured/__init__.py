"""Measured battery voltage: the one series type (:class:`VoltageSeries`) and its parts.

Modules, by concern: :mod:`.validate` (the rules, counted repair, the voltage range),
:mod:`.uncertainty` (calibration and noise of the level), :mod:`.align` (t = 0 at the launch;
estimates -> the model's supply input), :mod:`.stream` (:class:`VoltageFilter`, the streaming
filter filter_node runs), :mod:`.csvfile` (reading ``t, u`` CSV files) and :mod:`.series`
(:class:`VoltageSeries`, what one measured series means everywhere, and
:class:`EstimateCollector`, the nodes' and the main job's estimates -> series); :mod:`.rerun`
(:class:`~.rerun.RerunRule`: when a moved voltage reruns the filtering process).
"""
from racecar_sim_ros.measured.align import (ALIGNMENTS, align_series, estimates_supply,  # noqa: F401
                                            launch_index, measured_supply)
from racecar_sim_ros.measured.csvfile import load_voltage_csv  # noqa: F401
from racecar_sim_ros.measured.series import EstimateCollector, VoltageSeries  # noqa: F401
from racecar_sim_ros.measured.stream import (ESTIMATE_PERIOD_S, MAX_ESTIMATES, TAU_S, Estimate, StreamCounters,  # noqa: F401
                                             VoltageFilter, primary_source)
from racecar_sim_ros.measured.uncertainty import (GAIN_REL, OFFSET_V, VoltageUncertainty,  # noqa: F401
                                                  calibration_v, estimate_noise_sigma, estimate_uncertainty,
                                                  time_weighted_mean)
from racecar_sim_ros.measured.validate import (U_MAX_V, U_MIN_V, RepairReport, VoltageSeriesError,  # noqa: F401
                                               validate_series)
