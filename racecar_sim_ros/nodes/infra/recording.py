"""Recording what a node publishes to MCAP, and what every suite node shares as a Node.

Every node has the ROS parameter ``record_path`` (string, '' = off). When set, each message the
node publishes through :meth:`Recorder.publisher` is also written (serialized CDR, log time =
publish time) to that MCAP file; :meth:`Recorder.close` finishes the file (summary + index) and
is called from the node's ``close()`` on shutdown (SIGINT/SIGTERM).

:class:`RecordingNode` is the base of the suite's nodes: it lives in ``/racecar``
(``logs.topics.NAMESPACE``) unless a namespace is given (``namespace=``, or ``-r __ns:=/car1``,
which wins), and its topics and services are created with relative names, so the namespace moves
all of them; an integer is accepted where a double parameter is meant (``-p car.m0:=250``,
``ros2 param set ... car.m0 250``); the model's compiled kernels are loaded (numba's on-disk cache)
before the node offers anything, so its first request is as fast as later ones.

Writing never blocks a callback: :class:`BackgroundWriter` (used by :class:`Recorder` and by the
``recorder`` node) queues each serialized message and a thread of its own writes them (an MCAP
chunk is compressed and written to disk while the callbacks go on); nothing queued is dropped,
:meth:`BackgroundWriter.close` writes the rest and finishes the file. :func:`take_pending` lets
a subscription's callback take the messages already queued behind the one it got, in one go
(rclpy's executor costs about a millisecond per callback on a busy machine; a burst of a
thousand messages is then a handful of callbacks).
"""
from __future__ import annotations

import queue
import threading
import time

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message

from racecar_sim_ros.logs import topics
from racecar_sim_ros.logs.mcap_io import McapRecorder, ros2_schema_text
from racecar_sim_ros.logs.topics import Topic
from racecar_sim_ros.nodes.infra.conversions import type_name
from racecar_sim_ros.nodes.infra.param_checks import RangeRefusals
from racecar_sim_ros.nodes.infra.qos import qos_for
from racecar_sim_ros.nodes.infra.runner import check_overrides, describing, warm_up_kernels


#: at most this many queued messages are taken by one callback (the timers and services get a turn)
TAKE_LIMIT = 2000


def take_pending(sub, limit: int = TAKE_LIMIT, with_info: bool = False) -> list:
    """The messages already received on subscription ``sub`` that no callback has had yet (up to
    ``limit``), taken at once (raw bytes for a raw subscription), in order; ``with_info``: as
    (message, rmw message info) pairs. Called from the subscription's own callback, after the
    message the executor handed it: one executor turn for a whole queue, not one per message."""
    out: list = []
    take, msg_type, raw = sub.handle.take_message, sub.msg_type, sub.raw
    with sub.handle:
        while len(out) < limit:
            got = take(msg_type, raw)
            if got is None:
                break
            out.append(got if with_info else got[0])
    return out


class BackgroundWriter:
    """An :class:`~racecar_sim_ros.logs.mcap_io.McapRecorder` written by a thread of its own: the
    callers only queue (topic registrations, serialized messages, metadata, in order), so a chunk
    being compressed or a slow disk never holds up a subscription. ``counts`` are the messages
    queued per topic (every one of them is written); :meth:`flush` waits until the queue is
    written, :meth:`close` writes the rest and finishes the file (summary + index). A write the
    disk refuses (full) ends the writing (:class:`~racecar_sim_ros.logs.mcap_io.McapRecorder`):
    its error is kept in ``error`` and given at once to ``on_error`` (called once, from the writer
    thread); what is queued after it is counted in ``failed``, not written."""

    def __init__(self, mcap, name: str = "mcap-writer", on_error=None):
        self.mcap = mcap
        self.path = mcap.path
        self.counts: dict[str, int] = {}
        self.failed = 0
        self.error: Exception | None = None
        self.closed = False
        self._on_error = on_error
        self._writes = (mcap.add_topic, mcap.write, mcap.add_metadata)
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def add_topic(self, topic: str, type_name: str) -> None:
        """Register a topic: its schema is looked up here (an unknown type is refused at once), the
        registration is queued like the messages (a stalled disk holds up no caller)."""
        if topic not in self.counts:
            schema = ros2_schema_text(type_name)
            self.counts[topic] = 0
            self._q.put((self.mcap.add_topic, (topic, type_name, schema)))

    def write(self, topic: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Queue one serialized message (``topic`` registered before) at ``log_time_ns`` (now if None)."""
        self.counts[topic] += 1
        self._q.put((self.mcap.write, (topic, data, log_time_ns if log_time_ns is not None else time.time_ns())))

    def add_metadata(self, name: str, data: dict) -> None:
        self._q.put((self.mcap.add_metadata, (name, data)))

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            fn, args = item
            if self.error is not None and fn in self._writes:
                self.failed += 1  # writing stopped at the first refused write
                continue
            try:
                fn(*args)
            except Exception as e:  # a full disk: the first error is reported at once, the rest counted
                self.failed += 1
                self.error = e
                if self._on_error is not None:
                    self._on_error(e)

    def flush(self, timeout_s: float | None = None) -> bool:
        """Wait until everything queued so far is written; False after ``timeout_s``."""
        done = threading.Event()
        self._q.put((done.set, ()))
        return done.wait(timeout_s)

    def close(self) -> None:
        """Write what is queued, finish the file (as far as the disk lets it: a summary it refuses
        is one more ``failed``, its error in ``error`` if there was none). Idempotent."""
        if self.closed:
            return
        self.closed = True
        self._q.put(None)
        self._thread.join()
        try:
            self.mcap.close()
        except Exception as e:
            self.failed += 1
            self.error = self.error or e


class RecordingPublisher:
    """A publisher whose messages are also written to the recorder (if any)."""

    RETRY_S = 5.0

    def __init__(self, publisher, topic: str, recorder: "Recorder"):
        self._pub = publisher
        self.topic = topic
        self._rec = recorder
        self.failed = 0  # messages given up after RETRY_S (counted, logged)

    def publish(self, msg) -> None:
        """Publish (and record). On a lossless (KEEP_ALL) topic a reader that fell behind makes rcl
        refuse the publish after blocking: retry for up to ``RETRY_S`` (or until the recorder's
        ``publish_deadline``, set while a node shuts down), then count the message as not published
        and log it, instead of letting the exception take the node down."""
        self._rec.write(self.topic, msg)
        if self._rec.publish_deadline is not None and time.monotonic() > self._rec.publish_deadline:
            self.failed += 1  # shutting down and the subscribers did not keep up: recorded, not sent
            return
        deadline = None
        while True:
            try:
                self._pub.publish(msg)
                return
            except Exception as e:  # rclpy RCLError "cannot publish data"
                now = time.monotonic()
                if deadline is None:
                    deadline = now + self.RETRY_S
                    if self._rec.publish_deadline is not None:
                        deadline = min(deadline, self._rec.publish_deadline)
                if now > deadline:
                    self.failed += 1
                    self._rec.node.get_logger().error(
                        f"{self.topic}: a subscriber took nothing for {self.RETRY_S} s; message not published "
                        f"({self.failed} so far; it is in the recording if one is active): {e}",
                        throttle_duration_sec=10.0)
                    return
                time.sleep(0.002)

    def wait_for_all_acked(self, timeout_s: float) -> bool:
        from rclpy.duration import Duration

        return self._pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def get_subscription_count(self) -> int:
        return self._pub.get_subscription_count()


class Recorder:
    """Optional MCAP recording of a node's publications."""

    def __init__(self, node, path: str):
        self.node = node
        self.path = path
        self._mcap = BackgroundWriter(McapRecorder(path), f"{node.get_name()}-recording",
                                      on_error=self._write_failed) if path else None
        self.publishers: list[RecordingPublisher] = []
        self._resolved: dict[str, str] = {}  # relative topic name -> absolute (namespace, remaps)
        self._checked = False
        self.publish_deadline: float | None = None  # monotonic time after which publishes do not wait
        if self._mcap is not None:
            node.get_logger().info(f"recording publications to {path}")

    def _write_failed(self, e: Exception) -> None:
        self.node.get_logger().error(f"recording {self.path} stopped: {e}")

    @property
    def active(self) -> bool:
        return self._mcap is not None and not self._mcap.closed

    def publisher(self, msg_type, topic: str, qos) -> RecordingPublisher:
        if not self._checked:
            # the nodes declare every parameter before their first publisher: a typo under one of
            # their prefixes (-p car.no_such:=1) is refused here, before any start-up work
            self._checked = True
            check_overrides(self.node)
        pub = self.node.create_publisher(msg_type, topic, qos)
        full = pub.topic_name  # resolved (namespace, ~)
        if self._mcap is not None:
            self._mcap.add_topic(full, type_name(msg_type))
        rp = RecordingPublisher(pub, full, self)
        self.publishers.append(rp)
        return rp

    def publisher_for(self, msg_type, topic: Topic) -> RecordingPublisher:
        """A recording publisher on a topic of the contract (its relative name, so the node's
        namespace applies, and its delivery)."""
        return self.publisher(msg_type, topic.name, qos_for(topic))

    def resolve(self, topic: str) -> str:
        """The absolute name of ``topic`` as this node's publishers and subscriptions resolve it."""
        if topic.startswith("/"):
            return topic
        if topic not in self._resolved:
            self._resolved[topic] = self.node.resolve_topic_name(topic)
        return self._resolved[topic]

    def add_topic(self, topic: str, msg_type) -> None:
        """Record ``topic`` (relative names resolve in the node's namespace) as well."""
        if self._mcap is not None:
            self._mcap.add_topic(self.resolve(topic), type_name(msg_type))

    def write(self, topic: str, msg, log_time_ns: int | None = None) -> None:
        """Record ``msg`` (serialized now, written by the writer thread)."""
        if self.active:
            self._mcap.write(self.resolve(topic), serialize_message(msg),
                             log_time_ns if log_time_ns is not None else time.time_ns())

    def write_serialized(self, topic: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Record a message that is serialized already (a raw subscription's CDR bytes)."""
        if self.active:
            self._mcap.write(self.resolve(topic), data, log_time_ns)

    @property
    def counts(self) -> dict[str, int]:
        return dict(self._mcap.counts) if self._mcap is not None else {}

    def close(self) -> None:
        failed = {p.topic: p.failed for p in self.publishers if p.failed}
        if failed:
            self.node.get_logger().warn(f"not published (subscribers did not keep up): {failed}"
                                        + (f"; all are in {self.path}" if self._mcap is not None else ""))
        if self._mcap is not None and not self._mcap.closed:
            self._mcap.close()
            self.node.get_logger().info(f"recording finished: {self.path} ({sum(self._mcap.counts.values())} messages)")
            if self._mcap.failed:
                self.node.get_logger().error(f"{self._mcap.failed} writes to {self.path} failed: {self._mcap.error}")


class RecordingNode(RangeRefusals, Node):
    """A node with the ``record_path`` parameter and its :class:`Recorder` (``self.rec``);
    :meth:`close` (called by runner.run_node on shutdown) finishes the recording. Namespace
    ``/racecar`` unless one is given (a ``__ns`` remap wins over both)."""

    RECORD_DESCRIPTION = "MCAP file recording everything this node publishes ('' = off)"
    #: load the model's kernels (once per process) before the subclass creates its services
    WARM_UP_KERNELS = True

    def __init__(self, name: str, **kwargs):
        kwargs.setdefault("namespace", topics.NAMESPACE)
        super().__init__(name, **kwargs)
        if self.WARM_UP_KERNELS and not describing():  # --help: the parameters only
            try:
                warm_up_kernels()
            except Exception as e:  # the node's own first run reports it properly
                self.get_logger().warn(f"loading the compiled kernels failed: {e}")
        self.add_pre_set_parameters_callback(self._widen_integers)
        self.declare_parameter("record_path", "", ParameterDescriptor(description=self.RECORD_DESCRIPTION,
                                                                      read_only=True))
        self.rec = Recorder(self, self.get_parameter("record_path").value)

    def declare_parameters(self, namespace, parameters, ignore_override=False):
        """As Node's, but an integer override (params file, ``-p``) of a double parameter is taken
        as that double instead of failing with "expecting type DOUBLE"."""
        for p in parameters:
            name = f"{namespace}.{p[0]}" if namespace else p[0]
            default = p[1] if len(p) > 1 else None
            override = self._parameter_overrides.get(name)  # rclpy keeps the overrides there (Jazzy)
            if override is not None and (isinstance(default, float) or default is Parameter.Type.DOUBLE):
                self._parameter_overrides[name] = _widened(override)
        return super().declare_parameters(namespace, parameters, ignore_override)

    def _widen_integers(self, params: list[Parameter]) -> list[Parameter]:
        """Pre-set callback: an integer set on a (statically typed) double parameter becomes a double."""
        out = []
        for p in params:
            if p.type_ == Parameter.Type.INTEGER and self.has_parameter(p.name):
                d = self.describe_parameter(p.name)
                if d.type == ParameterType.PARAMETER_DOUBLE and not d.dynamic_typing:
                    p = _widened(p)
            out.append(p)
        return out

    def close(self) -> None:
        self.rec.close()


def _widened(p: Parameter) -> Parameter:
    """An INTEGER parameter as the DOUBLE of the same value (anything else unchanged)."""
    if p.type_ == Parameter.Type.INTEGER:
        return Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
    return p
