"""Delivery accounting: what a publisher says it published and could not deliver, what a reader
compares it with, and how soon a process that died leaves the graph.

A dead reader. The suite's lossless topics are reliable KEEP_ALL (``logs.topics.LOSSLESS``): a
writer keeps every sample until each matched reader has acknowledged it, and Fast DDS keeps a
reader matched until its participant's lease runs out (20 s by default). A SIGKILLed reader
acknowledges nothing, so once the writer's history is full (5000 samples) every publish blocks:
measured on this machine, a 1000 msg/s stream fell to 0 msg/s for 15 s for every other
subscriber. A QoS liveliness lease does not help (it is the *writer's* liveliness; measured: the
same 16 s stall); a short *participant* lease does (measured: no stall, nothing lost):
:func:`use_short_lease` makes this process announce a lease of :data:`PARTICIPANT_LEASE_S`, so
writers drop it that soon after it dies. Call it before ``rclpy.init``; the recorder, the replay
and sim_node do. A user's own Fast DDS profile (``FASTRTPS_DEFAULT_PROFILES_FILE``) wins.

Publisher side: :class:`DeliveryReport` counts per topic what the node published, what it gave up
(not delivered to anyone: a subscriber took nothing for too long), how many subscribers are
matched and how many left, and sends it as one ``DiagnosticStatus`` on ``/diagnostics`` (name
``racecar_sim: <node> delivery``, hardware_id ``pid <pid>``, keys ``<topic>.published``,
``<topic>.not_delivered``, ``<topic>.subscribers``, ``<topic>.subscribers_left``, and ``final``:
"True" on the report a node sends when it will publish no more, its final count).
``<topic>.subscribers`` is the writer's matched count: a sender-side confirmation that a reader
will get what is published from then on (docs/handoffs.md).
Reader side: :func:`reported_published` reads the counts back out of a DiagnosticArray (the
recorder compares them with what it received), :func:`reported_final` which reports were final
and :func:`reported_key` any other key (e.g. the matched subscribers).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from racecar_sim_ros.logs import topics
from racecar_sim_ros.nodes.infra.qos import qos_for

#: how long after its last sign of life a participant of this process is dropped by the others [s]
PARTICIPANT_LEASE_S = 3
#: how often this process announces that it is alive (several announcements per lease) [s]
LEASE_ANNOUNCEMENT_S = 0.5
#: heartbeat period of every reliable writer of this process [ms]
HEARTBEAT_MS = 100
#: the environment variables Fast DDS reads its XML profile from (2.x, 3.x)
PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
FAST_DDS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
#: DiagnosticStatus names of delivery reports start and end so
REPORT_PREFIX, REPORT_SUFFIX = "racecar_sim: ", " delivery"

_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- racecar_sim_ros (nodes/infra/delivery.py): a process that dies is dropped by the others after
     {PARTICIPANT_LEASE_S} s, instead of Fast DDS's 20 s during which it blocks reliable writers -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">@TRANSPORTS@
  <participant profile_name="racecar_sim_short_lease" is_default_profile="true">
    <rtps>@USER_TRANSPORTS@
      <builtin>
        <discovery_config>
          <leaseDuration><sec>{PARTICIPANT_LEASE_S}</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>{int(LEASE_ANNOUNCEMENT_S)}</sec>
            <nanosec>{int(round(LEASE_ANNOUNCEMENT_S % 1 * 1e9))}</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <!-- reliable writers announce what they hold every {HEARTBEAT_MS} ms (Fast DDS: 3 s), so a writer whose
       readers' queues were full learns of their acknowledgements at once: a replay at rate 0 and
       a node's shutdown no longer wait up to 3 s for the next heartbeat -->
  <data_writer profile_name="racecar_sim_fast_heartbeat" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{HEARTBEAT_MS * 1000000}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


#: this host only: UDPv4 bound to the loopback interface, plus shared memory, and no built-in
#: transports (so no socket on another interface: a host naming this one in ROS_STATIC_PEERS gets no answer)
_HOST_ONLY = ("""
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>racecar_sim_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>racecar_sim_shm</transport_id>
      <type>SHM</type>
    </transport_descriptor>
  </transport_descriptors>""", """
      <userTransports>
        <transport_id>racecar_sim_udp_loopback</transport_id>
        <transport_id>racecar_sim_shm</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>""")


def profile_text(host_only: bool = False) -> str:
    """The Fast DDS profile of :func:`use_short_lease`; ``host_only``: also this host's transports only."""
    transports, user = _HOST_ONLY if host_only else ("", "")
    return _PROFILE.replace("@TRANSPORTS@", transports).replace("@USER_TRANSPORTS@", user)


def use_short_lease(host_only: bool = False) -> str | None:
    """Make this process (and its children) announce a :data:`PARTICIPANT_LEASE_S` participant
    lease: sets the Fast DDS profile variables to a profile file (written once per user into the
    temp folder). ``host_only`` (the main job's private graph): the participants also use only
    UDP on 127.0.0.1 and shared memory, so no other host can discover them, whatever its
    ROS_STATIC_PEERS and domain id. Returns the path; None when a profile is already set or the
    RMW is not Fast DDS. Must run before ``rclpy.init`` (the participant reads its profile when it
    is created)."""
    if any(os.environ.get(v) for v in PROFILE_ENV):
        return None
    if os.environ.get("RMW_IMPLEMENTATION", FAST_DDS_RMWS[0]) not in FAST_DDS_RMWS:
        return None
    text = profile_text(host_only)
    digest = hashlib.sha1(text.encode()).hexdigest()[:10]
    path = Path(tempfile.gettempdir()) / f"racecar_sim_ros-fastdds-{os.getuid()}-{digest}.xml"
    if not path.is_file() or path.read_text() != text:
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(text)
        os.replace(tmp, path)  # atomic: a process starting at the same time reads a whole file
    for v in PROFILE_ENV:
        os.environ[v] = str(path)
    return str(path)


@dataclass
class _Counts:
    publisher: object  # has get_subscription_count()
    count: Callable[[], int] | None = None  # the messages handed to the publisher, counted by the node
    attempted: int = 0
    failed_extra: int = 0  # not delivered, counted here (publishers without their own count)
    seen_subscribers: int = 0
    subscribers_left: int = 0

    def not_delivered(self) -> int:
        return int(getattr(self.publisher, "failed", 0)) + self.failed_extra

    def handed(self) -> int:
        return (self.count() if self.count is not None else 0) + self.attempted

    def poll_subscribers(self) -> int:
        try:
            now = self.publisher.get_subscription_count()
        except Exception:  # the node is being destroyed
            return self.seen_subscribers
        if now < self.seen_subscribers:
            self.subscribers_left += self.seen_subscribers - now
        self.seen_subscribers = now
        return now


class DeliveryReport:
    """Per-topic delivery counts of one node, published as one DiagnosticStatus on /diagnostics.

    ``track(topic, publisher)`` once per publisher (a publisher with a ``failed`` attribute, e.g.
    nodes.infra.recording.RecordingPublisher, reports its own given-up messages), then ``published(topic)``
    for each message handed to it (or ``not_delivered(topic)``), or ``track(topic, publisher,
    count)`` with a function giving that number; ``publish()`` sends the counts.
    Subscribers that left are seen when the matched count drops between two polls
    (``poll()``: at every ``publish()``, or more often from a timer)."""

    def __init__(self, node, name: str | None = None):
        self.node = node
        self.name = f"{REPORT_PREFIX}{name or node.get_fully_qualified_name()}{REPORT_SUFFIX}"
        self.hardware_id = f"pid {os.getpid()}"
        self._topics: dict[str, _Counts] = {}
        self._inputs: dict[str, object] = {}  # topic -> a subscription of this node (its matched writers reported)
        self.finished = False  # a final report was sent: every later one is final too (the counts stay)
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos_for(topics.DIAGNOSTICS))

    def track(self, topic: str, publisher, count: Callable[[], int] | None = None) -> None:
        """Count ``topic`` (absolute name) published through ``publisher`` (``count()``: how many
        messages the node handed to it, if the node counts them itself)."""
        self._topics.setdefault(topic, _Counts(publisher, count))

    def listen(self, topic: str, subscription) -> None:
        """Report the writers ``subscription`` (of ``topic``, absolute name) has matched, as
        ``<topic>.writers``: a sender learns from the reader's side that its writer is matched
        (``replay --confirmed-by``; the sender's own matched count can come first, and a volatile
        reader drops what a writer sent before the reader matched it)."""
        self._inputs[topic] = subscription

    def _writers(self) -> dict[str, int]:
        out = {}
        for t, sub in self._inputs.items():
            try:
                out[t] = sub.get_publisher_count()
            except Exception:  # the node is being destroyed
                out[t] = 0
        return out

    def published(self, topic: str, n: int = 1) -> None:
        """``n`` messages were handed to the publisher of ``topic`` (those it gave up are subtracted)."""
        self._topics[topic].attempted += n

    def not_delivered(self, topic: str, n: int = 1) -> None:
        """``n`` messages of ``topic`` were given up without being published."""
        c = self._topics[topic]
        c.attempted += n
        c.failed_extra += n

    def poll(self) -> None:
        for c in self._topics.values():
            c.poll_subscribers()

    def publish_on_match(self, period_s: float = 0.05, publish: Callable[[], object] | None = None) -> None:
        """Publish the report as soon as a tracked publisher's matched readers change (checked every
        ``period_s``), not only at the node's own status period: a sender waiting for this node's
        readers to be matched (replay --wait-for-readers) learns it within ``period_s`` of the match.
        ``publish``: what to send instead (the node's whole status, which carries this report)."""
        on_change(self.node, period_s, lambda: ([c.publisher.get_subscription_count() for c in self._topics.values()],
                                                self._writers()), publish or self.publish)

    def counts(self) -> dict[str, dict[str, int]]:
        """Topic -> published, not_delivered, subscribers, subscribers_left."""
        out = {}
        for t, c in self._topics.items():
            failed = c.not_delivered()
            out[t] = {"published": c.handed() - failed, "not_delivered": failed,
                      "subscribers": c.poll_subscribers(), "subscribers_left": c.subscribers_left}
        return out

    def status(self, final: bool = False) -> DiagnosticStatus:
        """The counts as one DiagnosticStatus; ``final``: the node will publish no more (so is every
        report after a final one was published)."""
        final = final or self.finished
        counts = self.counts()
        ds = DiagnosticStatus(name=self.name, hardware_id=self.hardware_id)
        lost = {t: c["not_delivered"] for t, c in counts.items() if c["not_delivered"]}
        ds.level = DiagnosticStatus.WARN if lost else DiagnosticStatus.OK
        total = sum(c["published"] for c in counts.values())
        ds.message = f"published {total} messages on {len(counts)} topics" + (
            "; not delivered (a subscriber took nothing for too long): "
            + ", ".join(f"{t} {n}" for t, n in lost.items()) if lost else "; every message delivered")
        ds.values = [KeyValue(key=f"{t}.{k}", value=str(v)) for t, c in counts.items() for k, v in c.items()]
        ds.values += [KeyValue(key=f"{t}.writers", value=str(n)) for t, n in self._writers().items()]
        ds.values.append(KeyValue(key="final", value=str(bool(final))))
        return ds

    def publish(self, final: bool = False, before=()) -> DiagnosticArray:
        """Send the counts (``final``: the last report, the node publishes nothing more), after the
        node's other DiagnosticStatus ``before`` in the same array: one writer, so a later report
        never arrives before an earlier one."""
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [*before, self.status(final)]
        self._pub.publish(arr)
        self.finished = self.finished or final
        return arr

    def wait_for_acked(self, timeout_s: float) -> bool:
        """Until every reliable /diagnostics reader has the reports sent so far."""
        from rclpy.duration import Duration

        return self._pub.wait_for_all_acked(Duration(seconds=timeout_s))


_NOTHING = object()


def on_change(node, period_s: float, value: Callable[[], object], action: Callable[[], object],
              callback_group=None, initial: object = _NOTHING):
    """A timer of ``node`` that calls ``action()`` whenever ``value()`` differs from what it was at
    the last check (every ``period_s``; from ``initial`` at the first, by default any value is a
    change): a report that follows the counts it carries within ``period_s`` instead of at the
    node's status period."""
    seen: list = [initial]

    def check() -> None:
        now = value()
        if now != seen[0]:
            seen[0] = now
            action()
    return node.create_timer(period_s, check, callback_group=callback_group)


def reported_published(array) -> dict[tuple[str, str], dict[str, int]]:
    """The delivery reports in a DiagnosticArray: (status name, hardware_id) -> topic -> published."""
    out: dict[tuple[str, str], dict[str, int]] = {}
    for st in _reports(array):
        got = out.setdefault((st.name, st.hardware_id), {})
        for kv in st.values:
            topic, _, key = kv.key.rpartition(".")
            if key == "published" and topic:
                try:
                    got[topic] = int(kv.value)
                except ValueError:
                    continue
    return out


def _reports(array):
    return [st for st in array.status if st.name.startswith(REPORT_PREFIX) and st.name.endswith(REPORT_SUFFIX)]


def reported_final(array) -> set[tuple[str, str]]:
    """The (status name, hardware_id) of the delivery reports in ``array`` that are final."""
    return {(st.name, st.hardware_id) for st in _reports(array)
            if any(kv.key == "final" and kv.value == "True" for kv in st.values)}


def reported_key(array, topic: str, key: str) -> dict[tuple[str, str], int]:
    """``<topic>.<key>`` of each delivery report in ``array`` that has it: (name, hardware_id) -> int."""
    out = {}
    for st in _reports(array):
        for kv in st.values:
            if kv.key == f"{topic}.{key}":
                try:
                    out[(st.name, st.hardware_id)] = int(kv.value)
                except ValueError:
                    pass
    return out


def reporting_node(status_name: str) -> str:
    """The node (fully qualified) a delivery report's DiagnosticStatus name is of."""
    return status_name[len(REPORT_PREFIX):-len(REPORT_SUFFIX)]
