"""Bring your own data: a team's logger file (CSV or NI TDMS) -> a ROS 2 MCAP the replay understands.

No ROS imports: messages are CDR-encoded from their ros2msg schemas by ``mcap_ros2``'s writer
(``register_msgdef`` + ``write_message`` with plain dicts); the schema texts are the installed
.msg files (:func:`racecar_sim_ros.logs.mcap_io.ros2_schema_text`, found via AMENT_PREFIX_PATH).

Input
-----
* CSV: one header row (or none: then the columns are ``1, 2, ...`` and the default mapping is the
  order ``time, voltage[, current, speed]``); ``#`` lines are comments; delimiter ``,``, ``;`` or
  tab (detected); ``decimal=","`` for decimal commas. Empty cells and ``nan`` are NaN.
* TDMS (npTDMS): a group, a voltage channel and optional current / speed / time channels. Without
  a time channel the time comes from the voltage channel's waveform properties
  (``wf_increment`` [s], ``wf_start_offset`` [s], ``wf_start_time`` = absolute start).

:class:`LogMapping` says which column/channel holds what and in which unit. Units (SI inside,
conversions here at the edge, factors from :mod:`racecar_sim_ros.model.units`): time
``s, ms, us, ns`` or ``datetime`` (ISO 8601 strings in a CSV, datetime64 channels in TDMS);
voltage ``V, mV``; current ``A, mA``; speed ``m/s, km/h, mph``.
A unit in the header (``voltage [mV]``, ``U (mV)``, ``u_mV``) or a TDMS ``unit_string`` property
is used when no unit is given; a given unit that contradicts it is an error. The voltage is
``voltage_scale * reading + voltage_offset_v`` (a 1:10 divider in front of an NI 9239: scale 10).
Current is read as positive when discharging (the usual logger convention; ``current_sign=-1``
for loggers that log discharge as negative).

Validation
----------
The voltage series goes through :func:`racecar_sim_ros.measured.series.validate_series` (the rules
the rest of the project uses: NaN/Inf, range ``[u_min_v, u_max_v]``, time order, duplicate
timestamps, gaps). The range is the project's one contract, ``measured.U_MIN_V .. U_MAX_V``
(filter_node's and compare-log's too), unless given (``--voltage-range``). ``bad_samples``
decides what happens with what it finds:

* ``"error"`` (default): any problem is a :class:`LogImportError` naming the column or channel,
  the index and value, and what is allowed;
* ``"drop"`` (``--repair``): the validator's counted repair; dropped rows are dropped from every
  topic, gaps stay gaps (the replay and the simulation interpolate across them). Before it, a
  corrupt time stamp (an isolated jump forward the next samples do not follow, e.g. ``1e300``
  once) is one dropped sample, counted as a time outlier (:func:`.checks.time_outliers`), instead
  of making every later sample "out of order". A TDMS file whose last segment is incomplete is
  read as far as it goes and every channel cut to the common length (``truncated``: samples
  dropped per channel, counted and reported);
* ``"keep"`` (``--keep-bad``): NaN and out-of-range voltage samples are written as they are and
  counted, so that a replay exercises the filter node's own rejection exactly as a live bridge
  would. Time must still be strictly increasing.

NaN cells in a current or speed column are counted; the current becomes NaN in that message (the
BatteryState convention for "not measured"), a speed sample is left out. With ``"error"`` they
are errors too.

Output topics (the filter node subscribes to them; names and types: :mod:`racecar_sim_ros.logs.topics`)
-------------------------------------------------------------------------------------------------------
* ``/racecar/battery`` ``sensor_msgs/msg/BatteryState``: header.stamp = sample time, voltage [V],
  current [A] *negative when discharging* (BatteryState convention; NaN when not logged),
  present = True, other fields NaN / unknown, location = the voltage column/channel name. One
  message per sample when the sample rate is at most ``high_rate_hz`` (default 2 kHz).
* above that rate: ``/racecar/battery_samples`` ``racecar_sim_interfaces/msg/VoltageSamples``
  batches (header.stamp = time of samples[0], sequence +1 per batch, channel, sample_period [s],
  unit "V", float32 samples; ``batch_s`` of samples, default 0.1 s; a batch never spans a gap or a
  dropped sample). If a current is logged, ``/racecar/battery`` then carries one BatteryState per
  batch with the batch means of voltage and current, stamped at the batch centre (a summary for
  plotting; the full-rate voltage is on ``/racecar/battery_samples``).
* ``/racecar/measured/velocity`` ``geometry_msgs/msg/TwistStamped`` when a speed is logged:
  twist.linear.x = v [m/s]; block means of the samples at most ``speed_rate_hz`` (default 100 Hz,
  None = every sample), stamped at the mean time of the block.
* ``/racecar/log_info`` ``std_msgs/msg/String``: one JSON message (:mod:`racecar_sim_ros.model.encoding`:
  source, mapping, counts, and whatever ``info`` the caller adds, e.g. ``synthetic: true``); the
  same as an MCAP metadata record named ``racecar_sim_log_info``.

The MCAP is written to ``<out>.part`` and renamed when complete: a failed write removes the
``.part`` file and leaves a previous ``<out>`` as it was.

Every message's MCAP log time (and publish time) is its header stamp in ns. Relative logger time
``t`` [s] becomes the stamp ``start_time + t`` (default start 0: simulated time from 0).

:func:`read_log_mcap` reads such a file back into a :class:`MeasuredLog` (time relative to the first
voltage sample, SI units, current positive when discharging) for the offline analysis.

A CSV is imported block by block in memory independent of its length (``blockwise``: the columns
spooled beside the output, the validator's counts by :mod:`racecar_sim_ros.measured.series_scan`,
the messages by :mod:`racecar_sim_ros.logs.stream_contract`); ``bad_samples="drop"``, a time
that steps back, TDMS and MDF files are read whole. Either way the MCAP is the same.

Modules: ``logfile`` (mapping, units, name recognition, :class:`LoggerData`), ``csv_reader``,
``tdms_reader``, ``reader`` (format, start time), ``checks`` (:class:`ImportOptions`, sample
checks), ``log_mcap`` (writing), ``blockwise`` (the block-wise CSV import), ``importer``
(:func:`import_log`), ``measured_log`` (reading back), ``log_window`` (a long log read by a window).
"""
from racecar_sim_ros.logs.logimport.checks import BAD_SAMPLES, ImportOptions, check_samples
from racecar_sim_ros.logs.logimport.log_mcap import (METADATA_NAME, TOPIC_BATTERY, TOPIC_INFO, TOPIC_SAMPLES,
                                                     TOPIC_VELOCITY, TYPE_BATTERY, TYPE_INFO, TYPE_SAMPLES,
                                                     TYPE_VELOCITY, ImportSummary, write_log_mcap)
from racecar_sim_ros.logs.logimport.importer import import_log
from racecar_sim_ros.logs.logimport.logfile import (FORMATS, ROLE_SI, ROLES, LoggerData, LogImportError, LogMapping,
                                                    normalize_unit, role_units, split_name_unit)
from racecar_sim_ros.logs.logimport.measured_log import MeasuredLog, read_log_mcap
from racecar_sim_ros.logs.logimport.reader import detect_format, parse_start_time, read_logger_file

__all__ = ["BAD_SAMPLES", "FORMATS", "METADATA_NAME", "ROLES", "ROLE_SI", "TOPIC_BATTERY", "TOPIC_INFO",
           "TOPIC_SAMPLES", "TOPIC_VELOCITY", "TYPE_BATTERY", "TYPE_INFO", "TYPE_SAMPLES", "TYPE_VELOCITY",
           "ImportOptions", "ImportSummary", "LogImportError", "LogMapping", "LoggerData", "MeasuredLog",
           "check_samples", "detect_format", "import_log", "normalize_unit", "parse_start_time", "read_log_mcap",
           "read_logger_file", "role_units", "split_name_unit", "write_log_mcap"]
