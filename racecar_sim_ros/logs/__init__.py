"""Layer 3, logs: the topic and type contract (``topics``), time stamps (``stamps``), MCAP reading and
writing in the ROS 2 profile (``mcap_io``), the one BatteryState CDR writer and reader
(``cdr_battery``) and logger-file import into such MCAPs (``logimport``).
No ROS imports."""
