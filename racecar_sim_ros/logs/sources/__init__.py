"""The logger bridge's sources, without ROS: one module per source, one read interface
(:class:`~racecar_sim_ros.logs.sources.base.Source`: open / start / read a block / stop / close),
every sample stamped by the source's own clock.

* ``nidaqmx``: NI-DAQmx, continuous hardware-timed acquisition of one analog input
  (:mod:`.nidaqmx_source`);
* ``can``: python-can + cantools with the team's DBC (:mod:`.can_source`; what the DBC's
  signals mean: :mod:`.dbc`);
* ``file``: a CSV or TDMS file a logger is still writing, import-log's mapping (:mod:`.file_source`).

``nodes/logger_bridge.py`` turns the blocks into ROS messages by the measured-log contract
(:class:`racecar_sim_ros.logs.stream_contract.LiveStream`), as import-log does.
"""
from racecar_sim_ros.logs.sources.base import Block, Counts, SampleClock, Source, SourceError
from racecar_sim_ros.logs.sources.can_source import CanConfig, CanSource
from racecar_sim_ros.logs.sources.dbc import BAD_KINDS, FRAME_KINDS, frame_summary
from racecar_sim_ros.logs.sources.file_source import FileConfig, FileSource
from racecar_sim_ros.logs.sources.nidaqmx_source import (DRIVER_MISSING, AcquisitionTask, NidaqmxConfig,
                                                         NidaqmxSource, NiTask)

#: the values of the bridge's ``source`` parameter
SOURCES = ("nidaqmx", "can", "file")

__all__ = ["BAD_KINDS", "DRIVER_MISSING", "FRAME_KINDS", "SOURCES", "AcquisitionTask", "Block", "CanConfig", "CanSource",
           "Counts", "FileConfig", "FileSource", "NiTask", "NidaqmxConfig", "NidaqmxSource", "SampleClock",
           "Source", "SourceError", "frame_summary"]
