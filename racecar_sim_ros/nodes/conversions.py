"""Messages <-> core types: the one place where ROS message classes meet the numerical core."""
from __future__ import annotations

import importlib

from racecar_sim_ros.logs.mcap_io import McapFormatError


def message_class(type_name: str):
    """The generated class of 'pkg/msg/Type'; a clear error if the package is not installed."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise McapFormatError(f"schema name {type_name!r} is not a ROS 2 message type (pkg/msg/Type)")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        raise McapFormatError(f"message type {type_name} is not available here (package {parts[0]} "
                              "not installed or built)") from None
