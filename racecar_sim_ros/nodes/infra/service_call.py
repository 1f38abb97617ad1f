"""Calling services from a program that is not a node executable: the main job, and
``racecar_sim service-call`` (``ros2 service call`` for machines without the ros2 CLI).

    racecar_sim service-call /racecar/optimize_gear_ratio racecar_sim_interfaces/srv/OptimizeGearRatio \\
        "{task: time_to_speed, target: 11.1111, lower: 3.0, upper: 5.0, method: exact}"

:func:`call` takes the same arguments and gives the same output as ``ros2 service call``
(request in YAML, the response printed as its repr), so docs/ros.md's examples work with either.
:func:`spin_until` and :func:`call_service` are the waiting and the calling both use.
"""
from __future__ import annotations

import re
import time

from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes.infra.conversions import interface_class


class ServiceCallError(RacecarError):
    """A request that cannot be built: names the field, the value and what the field's type allows."""


_INT_RANGES = {f"{s}int{b}": ((0, 2 ** b - 1) if s else (-(2 ** (b - 1)), 2 ** (b - 1) - 1))
               for s in ("", "u") for b in (8, 16, 32, 64)}
_INT_RANGES.update(octet=(0, 255), char=(0, 255), byte=(0, 255))


def _field_value(name: str, typ: str, v):
    """``v`` as a value of the ROS field type ``typ``; a value the type cannot hold is refused
    (never wrapped: z2_max = 100000 is not 34464)."""
    if typ in _INT_RANGES:
        lo, hi = _INT_RANGES[typ]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v):
            raise ServiceCallError(f"request field {name} = {v!r}: {typ} needs a whole number in [{lo}, {hi}]")
        if not lo <= int(v) <= hi:
            raise ServiceCallError(f"request field {name} = {v!r}: outside the range of {typ}, [{lo}, {hi}]")
        return int(v)
    if typ in ("double", "float"):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ServiceCallError(f"request field {name} = {v!r}: {typ} needs a number")
        return float(v)
    if typ == "boolean":
        if not isinstance(v, bool):
            raise ServiceCallError(f"request field {name} = {v!r}: boolean needs true or false")
        return v
    if typ == "string":
        if not isinstance(v, str):
            raise ServiceCallError(f"request field {name} = {v!r}: string needs text (quote it)")
        return v
    return v


_SEQUENCE = re.compile(r"^sequence<([^,>]+)(?:, \d+)?>$|^([^\[]+)\[\d*\]$")


def _value(name: str, typ: str, v):
    """``v`` as a value of the field type ``typ``: a nested message from a mapping, a sequence or
    array from a list (element by element), a bounded string as a string, else :func:`_field_value`."""
    m = _SEQUENCE.match(typ)
    if m:
        if not isinstance(v, (list, tuple)):
            raise ServiceCallError(f"request field {name} = {v!r}: {typ} needs a list, e.g. [1, 2]")
        return [_value(f"{name}[{k}]", m[1] or m[2], x) for k, x in enumerate(v)]
    if typ.startswith("string<="):
        typ = "string"
    if "/" in typ:
        return _fill(interface_class(typ, "msg")(), v, name)  # 'pkg/Type' of a nested message
    return _field_value(name, typ, v)


def _fill(msg, data, prefix: str = ""):
    """``msg`` with the fields of the YAML mapping ``data`` (nested mappings for nested messages,
    as ``ros2 service call`` takes them); a field it does not have is refused with its fields."""
    where = f"{prefix}." if prefix else ""
    if not isinstance(data, dict):
        raise ServiceCallError(f"request field {prefix} = {data!r}: a message needs a mapping like {{field: value}}")
    fields = msg.get_fields_and_field_types()
    for k, v in data.items():
        if k not in fields:
            raise ServiceCallError(f"request field {where}{k!r} unknown; fields: {', '.join(fields)}")
        setattr(msg, k, _value(f"{where}{k}", fields[k], v))
    return msg


def build_request(cls, text: str):
    """The request of service class ``cls`` from a YAML mapping of its fields (nested mappings
    for nested messages, lists for sequences)."""
    import yaml

    try:
        data = yaml.safe_load(text) if text else {}
    except yaml.YAMLError as e:
        raise ServiceCallError(f"request {text!r}: not YAML ({str(e).splitlines()[0]})") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ServiceCallError(f"request {text!r}: expected a YAML mapping like \"{{task: time_to_speed}}\"")
    return _fill(cls.Request(), data)


def spin_until(executor, done, timeout_s: float, what: str, check=None, step_s: float = 0.05) -> None:
    """Spin ``executor`` until ``done()`` is true. After ``timeout_s`` seconds: TimeoutError
    ``"<what> within <timeout_s> s"``. ``check()``, if given, runs every step (it may raise, e.g.
    for a child process that died)."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} within {timeout_s:g} s")
        if check is not None:
            check()
        executor.spin_once(timeout_sec=step_s)


def call_service(node, executor, srv_type, name: str, request, timeout_s: float = 60.0,
                 ready_timeout_s: float | None = None, check=None):
    """Call service ``name`` once from ``node`` (spun by ``executor``); returns the response.

    Waits ``ready_timeout_s`` (default ``timeout_s``) for the service, then ``timeout_s`` for the
    answer; TimeoutError naming the service otherwise. ``check`` as in :func:`spin_until`."""
    return call_service_many(node, executor, srv_type, name, [request], timeout_s, ready_timeout_s, check)[0]


def call_service_many(node, executor, srv_type, name: str, requests: list, timeout_s: float = 60.0,
                      ready_timeout_s: float | None = None, check=None, at_once: int | None = None) -> list:
    """Send ``requests`` to service ``name`` through one client (a new client per call costs a
    discovery round each), at most ``at_once`` outstanding (None: all; a server that refuses
    requests beyond its workers needs its worker count here); returns the responses in order.
    Timeouts and ``check`` as in :func:`call_service` (``timeout_s`` for each group's answers)."""
    client = node.create_client(srv_type, name)
    try:
        spin_until(executor, client.service_is_ready, ready_timeout_s or timeout_s,
                   f"service {name} not available", check)
        step = at_once or len(requests) or 1
        answers: list = []
        for k in range(0, len(requests), step):
            futures = [client.call_async(r) for r in requests[k:k + step]]
            spin_until(executor, lambda: all(f.done() for f in futures), timeout_s,
                       f"no response from {name}" + (f" to {sum(not f.done() for f in futures)} of {len(futures)} "
                                                     "requests" if len(requests) > 1 else ""), check)
            answers += [f.result() for f in futures]
        return answers
    finally:
        node.destroy_client(client)


def call(service: str, type_name: str, request_yaml: str = "", timeout_s: float = 60.0):
    """Call a service once (own rclpy context); returns (request, response)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    cls = interface_class(type_name, "srv")
    req = build_request(cls, request_yaml)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node("racecar_service_call")
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            return req, call_service(node, executor, cls, service, req, timeout_s)
        finally:
            executor.shutdown()
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
