"""foxglove_bridge: the suite's graph, live, over the Foxglove WebSocket protocol (``foxglove-sdk``).

    foxglove_bridge [--address 127.0.0.1] [--port 8765] [--topics PATTERN ...] [--ros-args ...]

Topics. Every topic of the suite (default: every topic in the node's namespace, ``/racecar``, and
``/clock`` and ``/diagnostics``; ``--topics`` / the ``topics`` parameter: names or glob patterns,
relative ones in the namespace) is found as it appears (the graph is searched every
:data:`DISCOVERY_PERIOD_S`) and advertised as a channel with message encoding ``cdr`` and schema
encoding ``ros2msg``, its schema the text the recorder writes into MCAP files
(``logs.mcap_io.ros2_schema_text``). Each is subscribed raw: the CDR bytes go to the clients as
they came, never decoded. The subscription's QoS follows the publishers (reliable when all are,
latched when all are) with a history of ``queue_depth`` messages: when the viewers fall behind,
messages are dropped here (and counted, below); the suite is never slowed down. A latched topic's
last message is sent again to each client that subscribes to it later (the latest sensitivity
report is there when the panel opens). A topic whose publishers are gone is unadvertised; a type
without a ``.msg`` definition (an action's feedback message) is not bridged (logged once).

Services. The gear-ratio service (``optimize_gear_ratio``) and the filter service (``run_filter``)
are advertised to Foxglove's service-call panel while they are on the graph, with their ros2msg
request/response schemas in ``cdr``. A call's request is deserialised into the ROS request type,
sent with an rclpy client (asynchronously: the executor keeps spinning, the SDK's thread waits for
the answer), and the ROS response is serialised back unchanged: the answer is exactly what the ROS
service answers. A request that does not decode, a missing service or no answer within
``service_timeout_s`` is a ``serviceCallFailure`` with the reason; malformed frames, unknown channel
or service ids get an error status from the SDK; the bridge keeps serving every other client.

Time. The server has the ``time`` capability: once ``/clock`` is published, the clients' time
is the latest ``/clock`` (sim time, e.g. the replayed log's time) and every forwarded message is
logged at that time (it stays at the last ``/clock`` when that stops, as ROS time does); before
any ``/clock``, the wall clock (so the clients' time jumps when a replay starts).

Address. ``address`` and ``port`` (parameters, or ``--address`` / ``--port``): 127.0.0.1:8765 by
default (this machine only); port 0 takes a free port. Any other address (``0.0.0.0``: all
interfaces) prints a warning: anyone who can reach it sees every topic and can call the services
(the protocol has no authentication). The line ``serving ws://HOST:PORT`` says where it listens.

Status on ``/diagnostics`` (``racecar_sim: <node>``, 1 Hz and on a change): per topic the matched
ROS publishers, the WebSocket subscriptions, the messages forwarded, and ``not_forwarded``: what
the publishers say they published (their delivery reports on ``/diagnostics``: replay, sim_node;
nodes.infra.delivery) minus what the bridge forwarded, i.e. what the viewers did not get (a burst beyond
``queue_depth``, a replay at ``--rate 0``, messages sent before the bridge subscribed); WARN while
that is not 0. Per service the calls and failures.

Clients must offer the subprotocol ``foxglove.sdk.v1`` (the SDK's name for the
``foxglove.websocket.v1`` protocol, the same messages; current Foxglove and Lichtblick releases offer
it; a client offering only ``foxglove.websocket.v1`` is refused with HTTP 400 by foxglove-sdk 0.30.3).
Known SDK behaviour: a subscription that arrives within a few milliseconds of a new channel's
advertisement can be answered "Unknown channel ID" (the channel is advertised before it can be
subscribed to); subscribing again works.
"""
from __future__ import annotations

import argparse
import fnmatch
import ipaddress
import os
import re
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import foxglove
from foxglove import Channel, MessageSchema, Schema, Service, ServiceSchema
from diagnostic_msgs.msg import DiagnosticArray
from foxglove.websocket import Capability
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.mcap_io import SEPARATOR, McapFormatError, ros2_schema_text
from racecar_sim_ros.logs.stamps import stamp_to_ns
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes.infra.conversions import diagnostic_array, interface_class
from racecar_sim_ros.nodes.infra.delivery import reported_published
from racecar_sim_ros.nodes.infra.qos import qos, qos_for
from racecar_sim_ros.nodes.infra.runner import node_main

#: the services served to Foxglove's service-call panel: (name relative to the namespace, type)
SERVICES = ((topics.OPTIMIZE_GEAR_RATIO, "racecar_sim_interfaces/srv/OptimizeGearRatio"),
            (topics.RUN_FILTER, "racecar_sim_interfaces/srv/RunFilter"))
#: what is bridged by default: every topic of the namespace, and the global ones the suite uses
DEFAULT_TOPICS = ("*", topics.CLOCK.name, topics.DIAGNOSTICS.name)
DEFAULT_ADDRESS, DEFAULT_PORT = "127.0.0.1", 8765
#: how often the graph is searched for new topics and services [s]
DISCOVERY_PERIOD_S = 0.5
#: how often the time is sent to the clients and the status may be published [s]
TICK_S = 0.1
#: the status on /diagnostics at least this often [s]
STATUS_PERIOD_S = 1.0
SUBPROTOCOL = "foxglove.sdk.v1"


class ServiceCallFailed(RacecarError):
    """A Foxglove service call the bridge cannot answer with the ROS response (the SDK sends the
    client a serviceCallFailure with this message)."""


class BridgeStartError(RacecarError):
    """The WebSocket server cannot start (address, port)."""


# --- schemas ------------------------------------------------------------------------------------

def _interface_file(pkg: str, kind: str, name: str) -> Path:
    """``share/<pkg>/<kind>/<name>.<kind>`` under the ament prefixes (the recorder's search path)."""
    prefixes = [p for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH")
                for p in os.environ.get(var, "").split(os.pathsep) if p] + [sys.prefix]
    for prefix in prefixes:
        path = Path(prefix) / "share" / pkg / kind / f"{name}.{kind}"
        if path.is_file():
            return path
    raise McapFormatError(f"interface definition {pkg}/{kind}/{name}.{kind} not found under AMENT_PREFIX_PATH")


def _message_types(message_class) -> list[str]:
    """The non-primitive field types ('pkg/Type') of a generated message class, in field order."""
    out = []
    for typ in message_class.get_fields_and_field_types().values():
        out += [t for t in re.findall(r"[A-Za-z][A-Za-z0-9_]*/[A-Za-z][A-Za-z0-9_]*", typ) if t not in out]
    return out


def with_dependencies(text: str, dependencies: list[str]) -> str:
    """A definition ``text`` followed by the definitions of its dependencies (and theirs), each
    once, in the ros2msg layout rosbag2 and the recorder write (``===``, ``MSG: pkg/Type``)."""
    sections: dict[str, str] = {}
    for dep in dependencies:
        parts = ros2_schema_text(dep).rstrip("\n").split(f"\n{SEPARATOR}\n")
        pkg, _, name = dep.rpartition("/")
        sections.setdefault(f"{pkg.split('/')[0]}/{name}", parts[0])
        for part in parts[1:]:
            head, _, body = part.partition("\n")
            sections.setdefault(head.removeprefix("MSG: "), body)
    out = [text.rstrip("\n")] + [f"{SEPARATOR}\nMSG: {k}\n{v}" for k, v in sections.items()]
    return "\n".join(out) + "\n"


def service_schema(type_name: str, srv_class) -> ServiceSchema:
    """The ServiceSchema of a ROS service type: request and response in cdr, their ros2msg schemas
    (the .srv halves, each with its dependencies), named ``<type>_Request`` / ``<type>_Response``."""
    pkg, _, name = type_name.split("/")
    request_text, _, response_text = _interface_file(pkg, "srv", name).read_text().partition("\n---")
    response_text = response_text.lstrip("-").lstrip("\n")

    def part(suffix: str, text: str, cls) -> MessageSchema:
        data = with_dependencies(text, _message_types(cls)).encode()
        return MessageSchema(encoding="cdr", schema=Schema(name=f"{type_name}_{suffix}", encoding="ros2msg", data=data))
    return ServiceSchema(type_name, request=part("Request", request_text, srv_class.Request),
                         response=part("Response", response_text, srv_class.Response))


# --- what is bridged ----------------------------------------------------------------------------

@dataclass
class BridgedTopic:
    """A ROS topic served as a Foxglove channel."""

    topic: str
    type_name: str
    channel: Channel
    latched: bool
    subscription: object = None
    matched: int = 0  # ROS publishers matched with the bridge's subscription now
    clients: int = 0  # WebSocket subscriptions to the channel now
    forwarded: int = 0  # messages handed to the server
    last: tuple[bytes, int] | None = None  # latched topics: the last message and its log time [ns]


@dataclass
class BridgedService:
    """A ROS service served to Foxglove's service-call panel."""

    name: str
    type_name: str
    srv_class: object
    client: object
    schema: ServiceSchema
    advertised: bool = False
    calls: int = 0
    failed: int = 0


@dataclass
class _Pending:
    """Service calls waiting for their ROS answer (woken on shutdown)."""

    events: set = field(default_factory=set)
    lock: threading.Lock = field(default_factory=threading.Lock)


class _Listener:
    """The SDK's ServerListener: WebSocket (un)subscriptions, on the SDK's threads."""

    def __init__(self, bridge: "FoxgloveBridge"):
        self.bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self.bridge.on_client_subscription(channel.id, +1)

    def on_unsubscribe(self, client, channel) -> None:
        self.bridge.on_client_subscription(channel.id, -1)


def is_loopback(address: str) -> bool:
    """True for an address that only this machine can reach (127.0.0.0/8, ::1, localhost)."""
    if address.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(address.strip("[]")).is_loopback
    except ValueError:
        return False


def exposure_warning(address: str, port: int, services: list[str]) -> str | None:
    """The warning for a server reachable from the network (None on loopback)."""
    if is_loopback(address):
        return None
    where = "all network interfaces" if address.strip("[]") in ("0.0.0.0", "::", "") else f"{address}"
    return (f"listening on {where} (port {port}): anyone on the network can see every bridged topic and call "
            f"{' and '.join(services)} (the Foxglove WebSocket protocol has no authentication); "
            f"use --address 127.0.0.1 unless the network is the team's own")


def ws_url(address: str, port: int) -> str:
    host = address if ":" not in address or address.startswith("[") else f"[{address}]"
    return f"ws://{host}:{port}"


class FoxgloveBridge(Node):
    """The bridge node: a foxglove-sdk WebSocket server fed from the graph (see the module doc)."""

    def __init__(self, **kwargs):
        kwargs.setdefault("namespace", topics.NAMESPACE)
        super().__init__("foxglove_bridge", **kwargs)
        self._declare_parameters()
        p = {n: self.get_parameter(n).value for n in ("address", "port", "topics", "queue_depth", "service_timeout_s")}
        self.address, self.queue_depth, self.service_timeout_s = p["address"], p["queue_depth"], p["service_timeout_s"]
        self.patterns = [self._absolute(t) for t in (p["topics"] or DEFAULT_TOPICS)]
        self.bridged: dict[str, BridgedTopic] = {}
        self.by_channel: dict[int, BridgedTopic] = {}
        self.skipped: dict[str, str] = {}  # topic -> why it is not bridged
        self._lock = threading.Lock()  # topics' client counts (SDK threads) vs the executor
        self._pending = _Pending()
        self._closing = False
        self._clock_ns: int | None = None
        self._dirty = True
        self._last_status = 0.0
        self._forwarded_before: dict[str, int] = {}  # topics unadvertised (no publisher) and maybe back later
        self._reports: dict[tuple[str, str], dict[str, int]] = {}  # delivery reports: publisher -> topic -> n
        self._lost: dict[str, int] = {}  # DDS message-lost events per topic
        self.bridged_services = [self._service(rel, type_name) for rel, type_name in SERVICES]
        self._fox_context = foxglove.Context()
        self.server = self._start_server(p["port"])
        self.port = self.server.port
        self._status_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos_for(topics.DIAGNOSTICS))
        self.create_subscription(Clock, topics.CLOCK.name, self._on_clock, qos(topics.Delivery(reliable=False, depth=10)))
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                 qos(topics.Delivery(reliable=True, depth=1000)))
        self.create_timer(DISCOVERY_PERIOD_S, self.discover)
        self.create_timer(TICK_S, self._tick)
        self.discover()
        log = self.get_logger()
        log.info(f"serving {ws_url(self.address, self.port)} (subprotocol {SUBPROTOCOL}); topics {' '.join(self.patterns)}; "
                 f"services {', '.join(s.name for s in self.bridged_services)}")
        warning = exposure_warning(self.address, self.port, [s.name for s in self.bridged_services])
        if warning:
            log.warn(warning)

    def _declare_parameters(self) -> None:
        self.declare_parameter("address", DEFAULT_ADDRESS, ParameterDescriptor(
            description="address the WebSocket server binds to (127.0.0.1: this machine only; 0.0.0.0: every "
                        "interface, anyone on the network can call the services)", read_only=True))
        self.declare_parameter("port", DEFAULT_PORT, ParameterDescriptor(
            description="TCP port of the WebSocket server (0: a free port, logged at start) [1]", read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=65535, step=1)]))
        self.declare_parameter("topics", list(DEFAULT_TOPICS), ParameterDescriptor(
            description="topics to bridge: names or glob patterns, relative ones in the node's namespace "
                        "(default: the namespace's topics, /clock, /diagnostics)", read_only=True))
        self.declare_parameter("queue_depth", 1000, ParameterDescriptor(
            description="messages per topic the bridge buffers from ROS; older ones are dropped when the viewers "
                        "fall behind (the suite is never slowed) [1]", read_only=True,
            integer_range=[IntegerRange(from_value=1, to_value=100000, step=1)]))
        self.declare_parameter("service_timeout_s", 600.0, ParameterDescriptor(
            description="how long a Foxglove service call waits for the ROS service's answer [s]", read_only=True))
        if not self.get_parameter("service_timeout_s").value > 0:
            raise BridgeStartError(f"parameter service_timeout_s = {self.get_parameter('service_timeout_s').value}: "
                                   "must be > 0 s")

    def _absolute(self, pattern: str) -> str:
        return pattern if pattern.startswith("/") else f"{self.get_namespace().rstrip('/')}/{pattern}"

    def _service(self, relative: str, type_name: str) -> BridgedService:
        cls = interface_class(type_name, "srv")
        name = self.resolve_service_name(relative)
        return BridgedService(name, type_name, cls, self.create_client(cls, name), service_schema(type_name, cls))

    def _start_server(self, port: int):
        try:
            return foxglove.start_server(
                name=f"racecar_sim {self.get_fully_qualified_name()}", host=self.address, port=port,
                capabilities=[Capability.Services, Capability.Time], supported_encodings=["cdr"],
                server_listener=_Listener(self), context=self._fox_context)
        except Exception as e:  # the SDK's RuntimeError "FoxgloveError: Failed to bind port: ..."
            reason = str(e).removeprefix("FoxgloveError: ")
            raise BridgeStartError(f"cannot serve on {ws_url(self.address, port)} (parameters address, port): "
                                   f"{reason}") from None

    # --- time --------------------------------------------------------------------------------

    def now_ns(self) -> int:
        """The log time of what is forwarded now: the latest /clock, else the wall clock [ns]."""
        return self._clock_ns if self._clock_ns is not None else time.time_ns()

    def _on_clock(self, msg: Clock) -> None:
        self._clock_ns = stamp_to_ns(msg.clock)

    def _tick(self) -> None:
        self.server.broadcast_time(self.now_ns())
        now = time.monotonic()
        if self._dirty or now - self._last_status >= STATUS_PERIOD_S:
            self._dirty, self._last_status = False, now
            self._publish_status()

    # --- topics -------------------------------------------------------------------------------

    def wanted(self, topic: str) -> bool:
        return topic not in topics.NOT_RECORDED and any(fnmatch.fnmatchcase(topic, p) for p in self.patterns)

    def discover(self) -> None:
        """Bridge the wanted topics that have publishers now; unadvertise those that lost theirs;
        advertise the services that came, withdraw those that went."""
        names = dict(self.get_topic_names_and_types())
        for topic, types in names.items():
            if topic in self.bridged or topic in self.skipped or not types or not self.wanted(topic):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                self._bridge(topic, types[0], infos)
        for topic in [t for t in self.bridged if t not in names or not self.count_publishers(t)]:
            self._unbridge(topic)
        self._update_services()

    def _bridge(self, topic: str, type_name: str, infos) -> None:
        try:
            schema = Schema(name=type_name, encoding="ros2msg", data=ros2_schema_text(type_name).encode())
            cls = interface_class(type_name)
        except RacecarError as e:
            self.skipped[topic] = str(e)
            self.get_logger().info(f"not bridged: {topic} ({type_name}): {e}")
            return
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        channel = Channel(topic, schema=schema, message_encoding="cdr", context=self._fox_context)
        b = BridgedTopic(topic, type_name, channel, latched)
        events = SubscriptionEventCallbacks(matched=lambda info: self._on_matched(b, info),
                                            message_lost=lambda info: self._on_lost(b, info))
        b.forwarded = self._forwarded_before.pop(topic, 0)  # bridged before: the count goes on
        delivery = topics.Delivery(reliable=reliable, keep_all=False, depth=self.queue_depth, latched=latched)
        with self._lock:
            self.bridged[topic] = b
            self.by_channel[channel.id()] = b
        b.subscription = self.create_subscription(cls, topic, lambda data: self._forward(b, data), qos(delivery),
                                                  raw=True, event_callbacks=events)
        self._dirty = True
        self.get_logger().info(f"bridging {topic} ({type_name}{', latched' if latched else ''}) as channel {channel.id()}")

    def _unbridge(self, topic: str) -> None:
        with self._lock:
            b = self.bridged.pop(topic)
            self.by_channel.pop(b.channel.id(), None)
        self.destroy_subscription(b.subscription)
        self._forwarded_before[topic] = b.forwarded
        b.channel.close()
        self._dirty = True
        self.get_logger().info(f"{topic}: no publisher any more; channel {b.channel.id()} unadvertised")

    def _forward(self, b: BridgedTopic, data: bytes) -> None:
        t = self.now_ns()
        b.forwarded += 1
        if b.latched:
            b.last = (data, t)
        b.channel.log(data, log_time=t)

    def _on_matched(self, b: BridgedTopic, info) -> None:
        b.matched = int(info.current_count)
        self._dirty = True

    def _on_lost(self, b: BridgedTopic, info) -> None:
        self._lost[b.topic] = int(info.total_count)
        self._dirty = True

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for who, counts in reported_published(msg).items():
            self._reports.setdefault(who, {}).update(counts)

    def not_forwarded(self) -> dict[str, int]:
        """Topic -> messages its publishers report published that the bridge did not forward
        (topics with a delivery report only)."""
        published: dict[str, int] = {}
        for counts in list(self._reports.values()):
            for t, n in counts.items():
                published[t] = published.get(t, 0) + n
        forwarded = dict(self._forwarded_before)
        forwarded.update({t: b.forwarded for t, b in list(self.bridged.items())})
        return {t: max(0, n - forwarded.get(t, 0), self._lost.get(t, 0)) for t, n in published.items() if self.wanted(t)}

    def on_client_subscription(self, channel_id: int, change: int) -> None:
        """A client (un)subscribed (an SDK thread): count it; a latched topic's last message goes
        out again, so the new subscriber has it."""
        with self._lock:
            b = self.by_channel.get(channel_id)
            if b is None:
                return
            b.clients = max(0, b.clients + change)
            last = b.last if change > 0 else None
        if last is not None:
            b.channel.log(last[0], log_time=last[1])
        self._dirty = True

    # --- services -----------------------------------------------------------------------------

    def _update_services(self) -> None:
        for s in self.bridged_services:
            ready = s.client.service_is_ready()
            if ready and not s.advertised:
                self.server.add_services([Service(s.name, schema=s.schema, handler=lambda req, s=s: self.call(s, req))])
                s.advertised = True
                self.get_logger().info(f"service {s.name} ({s.type_name}) advertised")
            elif not ready and s.advertised:
                self.server.remove_services([s.name])
                s.advertised = False
                self.get_logger().info(f"service {s.name} left the graph; withdrawn")
            else:
                continue
            self._dirty = True

    def call(self, s: BridgedService, request) -> bytes:
        """A Foxglove service call (on an SDK thread): the ROS service's answer, serialised; a
        ServiceCallFailed (the client's serviceCallFailure) when it cannot be had."""
        s.calls += 1
        self._dirty = True
        try:
            return self._call(s, request)
        except ServiceCallFailed as e:
            s.failed += 1
            self.get_logger().warn(f"service call {request.call_id} of client {request.client_id} failed: {e}")
            raise

    def _call(self, s: BridgedService, request) -> bytes:
        payload = bytes(request.payload)
        if request.encoding != "cdr":
            raise ServiceCallFailed(f"{s.name}: request encoding {request.encoding!r}: only 'cdr' is served")
        try:
            ros_request = deserialize_message(payload, s.srv_class.Request)
        except Exception as e:
            reason = " ".join(str(e).split())[:200]
            raise ServiceCallFailed(f"{s.name}: the request ({len(payload)} bytes) does not decode as "
                                    f"{s.type_name}_Request in CDR: {reason}") from None
        if not s.client.service_is_ready():
            raise ServiceCallFailed(f"{s.name}: the ROS service is not on the graph now")
        done = threading.Event()
        future = s.client.call_async(ros_request)
        future.add_done_callback(lambda _f: done.set())
        with self._pending.lock:
            self._pending.events.add(done)
        try:
            done.wait(self.service_timeout_s)
        finally:
            with self._pending.lock:
                self._pending.events.discard(done)
        if not future.done():
            s.client.remove_pending_request(future)
            why = "the bridge is shutting down" if self._closing else \
                f"no answer within service_timeout_s = {self.service_timeout_s:g} s"
            raise ServiceCallFailed(f"{s.name}: {why}")
        if future.exception() is not None:
            raise ServiceCallFailed(f"{s.name}: the call failed: {future.exception()}")
        return serialize_message(future.result())

    # --- status -------------------------------------------------------------------------------

    def status_values(self) -> dict:
        """What the status on /diagnostics reports (key -> value)."""
        with self._lock:
            bridged = list(self.bridged.values())
        values = {"url": ws_url(self.address, self.port), "topics_bridged": len(bridged),
                  "time_source": "/clock" if self._clock_ns is not None else "wall clock"}
        for b in bridged:
            values.update({f"{b.topic}.publishers_matched": b.matched, f"{b.topic}.ws_subscriptions": b.clients,
                           f"{b.topic}.forwarded": b.forwarded})
        values.update({f"{t}.not_forwarded": n for t, n in sorted(self.not_forwarded().items())})
        for s in self.bridged_services:
            values.update({f"{s.name}.advertised": s.advertised, f"{s.name}.calls": s.calls, f"{s.name}.failed": s.failed})
        for topic, why in self.skipped.items():
            values[f"{topic}.not_bridged"] = why
        return values

    def _publish_status(self) -> None:
        values = self.status_values()
        missed = {t: n for t, n in self.not_forwarded().items() if n}
        clients = sum(b.clients for b in list(self.bridged.values()))
        msg = f"{values['url']}: {values['topics_bridged']} topics, {clients} client subscriptions" + \
            (f"; not forwarded (published before the bridge subscribed, or faster than it takes them: see "
             f"queue_depth): {', '.join(f'{t} {n}' for t, n in missed.items())}" if missed else "")
        self._status_pub.publish(diagnostic_array(values, name=f"racecar_sim: {self.get_fully_qualified_name()}",
                                                  hardware_id="", ok=not missed, message=msg,
                                                  stamp=self.get_clock().now().to_msg()))

    def close(self) -> None:
        """Wake the waiting service calls, stop the server, unadvertise the channels."""
        self._closing = True
        with self._pending.lock:
            for event in self._pending.events:
                event.set()
        self.server.stop()
        for b in list(self.bridged.values()):
            b.channel.close()


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a whole number 0..65535") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port}: outside 0..65535")
    return port


def _parser() -> argparse.ArgumentParser:
    """The bridge's own arguments (those before --ros-args)."""
    ap = argparse.ArgumentParser(prog="foxglove_bridge", description=__doc__.splitlines()[0],
                                 epilog="Everything from --ros-args on goes to ROS (e.g. -r __ns:=/car1).")
    ap.add_argument("--address", help=f"bind address (default {DEFAULT_ADDRESS}; 0.0.0.0 = every interface, with a "
                    "warning); the same as -p address:=...")
    ap.add_argument("--port", type=_port, help=f"TCP port (default {DEFAULT_PORT}; 0 = a free one)")
    ap.add_argument("--topics", nargs="+", metavar="PATTERN", help="topics to bridge: names or glob patterns, relative "
                    "ones in the namespace (default: " + " ".join(DEFAULT_TOPICS) + ")")
    return ap


def _bridge(args) -> FoxgloveBridge:
    """The bridge of the parsed arguments (given ones override the parameters of the same name)."""
    overrides = [Parameter(n, value=v) for n, v in (("address", args.address), ("port", args.port),
                                                     ("topics", args.topics)) if v is not None]
    return FoxgloveBridge(parameter_overrides=overrides)


main = node_main(_bridge, parser=_parser)


if __name__ == "__main__":
    sys.exit(main())
