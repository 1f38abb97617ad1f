"""Time stamps: ROS ``builtin_interfaces/Time`` (sec, nanosec) <-> integer nanoseconds <-> seconds.

Works on any object with ``sec`` and ``nanosec`` attributes (a generated message field) and on the
dicts mcap_ros2 writes (``{"sec": .., "nanosec": ..}``), so it needs no ROS import.
"""
from __future__ import annotations

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp) -> int:
    """Nanoseconds of a stamp (object with sec/nanosec, or a dict with those keys)."""
    if isinstance(stamp, dict):
        return int(stamp["sec"]) * NS_PER_S + int(stamp["nanosec"])
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp) -> None:
    """Set a stamp object's sec/nanosec from nanoseconds."""
    stamp.sec = int(ns // NS_PER_S)
    stamp.nanosec = int(ns % NS_PER_S)


def seconds_to_stamp(t: float, stamp) -> None:
    """Set a stamp object from seconds (rounded to the nanosecond)."""
    ns_to_stamp(int(round(t * 1e9)), stamp)


def ns_to_dict(ns: int) -> dict:
    """A stamp as the dict mcap_ros2 serialises."""
    return {"sec": int(ns // NS_PER_S), "nanosec": int(ns % NS_PER_S)}
