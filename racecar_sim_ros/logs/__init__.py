"""Layer 3, logs: the topic and type contract (``topics``), time stamps (``stamps``), MCAP reading and
writing in the ROS 2 profile (``mcap_io``) and logger-file import into such MCAPs (``logimport``).
No ROS imports."""
