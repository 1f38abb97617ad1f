"""service-call: ``ros2 service call`` for machines without the ros2 CLI (PyPI installs).

    racecar_sim service-call /racecar/optimize_gear_ratio racecar_sim_interfaces/srv/OptimizeGearRatio \\
        "{task: time_to_speed, target: 11.1111, lower: 3.0, upper: 5.0, method: exact}"

Same arguments and the same output as ``ros2 service call`` (request in YAML, the response
printed as its repr), so the README's examples work with either.
"""
from __future__ import annotations

import importlib
import sys
import time


def service_class(type_name: str):
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "srv", parts[1]]
    if len(parts) != 3 or parts[1] != "srv":
        raise ValueError(f"service type {type_name!r}: expected pkg/srv/Type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.srv"), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f"service type {type_name} is not installed here") from None


def build_request(cls, text: str):
    import yaml

    data = yaml.safe_load(text) if text else {}
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ValueError(f"request {text!r}: expected a YAML mapping like \"{{task: time_to_speed}}\"")
    req = cls.Request()
    fields = req.get_fields_and_field_types()
    for k, v in data.items():
        if k not in fields:
            raise ValueError(f"request field {k!r} unknown; fields: {', '.join(fields)}")
        typ = fields[k]
        if typ in ("double", "float"):
            v = float(v)
        elif typ.startswith(("uint", "int")):
            v = int(v)
        elif typ == "boolean":
            v = bool(v)
        setattr(req, k, v)
    return req


def call(service: str, type_name: str, request_yaml: str = "", timeout_s: float = 60.0):
    """Call a service once; returns (request, response)."""
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    cls = service_class(type_name)
    req = build_request(cls, request_yaml)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node("racecar_service_call")
        cli = node.create_client(cls, service)
        deadline = time.monotonic() + timeout_s
        while not cli.wait_for_service(timeout_sec=0.2):
            if time.monotonic() > deadline:
                raise TimeoutError(f"service {service} not available within {timeout_s} s")
        fut = cli.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
        if not fut.done():
            raise TimeoutError(f"no response from {service} within {timeout_s} s")
        node.destroy_node()
        return req, fut.result()
    finally:
        rclpy.try_shutdown()

