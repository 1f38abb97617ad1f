"""recorder: record topics of the graph into one MCAP file (PyPI has no ros2 bag).

    recorder OUT.mcap [--topics /racecar/state /clock ...]   (default: every topic but /rosout)

Topics are discovered as they appear (every 0.2 s); each is subscribed raw (CDR bytes, no
decoding) with a QoS matching its publishers (latched topics are recorded from their last
sample). A callback takes every message already queued behind the one it got
(recording.take_pending) and only queues them: a writer thread of its own writes the file
(recording.BackgroundWriter), so a chunk being compressed or a slow disk does not hold up the
subscriptions, and a burst (a replay at --rate 0) costs a few callbacks, not one per message. Log time = receive time, or with ``--log-time header`` the header stamp of messages that
have one (the source's clock, e.g. the logger bridge's sample clock; a zero stamp or a message
without header: receive time). SIGINT/SIGTERM finish the file (summary + index); a killed
recorder leaves a file whose complete chunks are readable. The output must be a regular file (or a
new path) and not a file of another kind (a raw log); ``--chunk-size-kib`` is within
:data:`CHUNK_SIZE_KIB`; both are refused in one line before anything starts. A write the disk
refuses (full) stops the recorder at once: an ERROR line and a /diagnostics ERROR name the file
and the reason, the accounting below is printed, the exit code is 1, and the file keeps the
complete chunks written before (no summary: a truncated file).

What it missed, per topic, is counted, written into the file (MCAP metadata record
:data:`METADATA_NAME`) and logged on exit: messages the transport reported lost (DDS "message
lost": a writer with a bounded history overran this reader), sequence gaps of messages that carry
a counter (VoltageSamples.sequence, per channel), and the difference to what the publishers say
they published (their delivery reports on /diagnostics: replay, sim_node; nodes.infra.delivery), which
also covers messages sent before this recorder had subscribed. ``complete`` is "false" when a
missed message was found, "true" only when every topic a publisher counts was compared with that
publisher's *final* count (the report it sends when it will publish no more, nodes.infra.delivery) and
nothing was missed, and "unknown" otherwise: a count that is not final may be stale (a recorder
stopped for a while gets the reports again late, or never). Per topic ``<topic>.complete`` says
the same (topics no publisher counts, e.g. status and latched reports: "unknown").
"""
from __future__ import annotations

import argparse
import fnmatch
import struct
import sys
import time
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header

from racecar_sim_ros.logs.mcap_io import McapRecorder
from racecar_sim_ros.logs.topics import DIAGNOSTICS, NOT_RECORDED, Delivery
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.outputs import MCAP_MAGIC, check_output
from racecar_sim_ros.nodes.infra.conversions import interface_class
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport, reported_final, reported_published
from racecar_sim_ros.nodes.infra.qos import qos, qos_for
from racecar_sim_ros.nodes.infra.recording import BackgroundWriter, take_pending
from racecar_sim_ros.nodes.infra.runner import node_main

#: the MCAP metadata record with the per-topic accounting
METADATA_NAME = "racecar_sim_ros.recording"
#: the allowed MCAP chunk sizes [KiB] and the default
CHUNK_SIZE_KIB = (1, 65536)
DEFAULT_CHUNK_SIZE_KIB = 256
#: message types with a per-channel counter: type -> (counter field, channel field)
SEQUENCED = {"racecar_sim_interfaces/msg/VoltageSamples": ("sequence", "channel")}


@dataclass
class TopicAccount:
    """What the recorder knows about one topic's delivery."""

    lost_in_transport: int = 0  # DDS message-lost events (total_count)
    sequence_gaps: int = 0  # counter values skipped (messages with a sequence field)
    sequence_resets: int = 0  # a counter that went back (the source restarted): not counted as gaps
    latched: bool = False  # a state topic (TRANSIENT_LOCAL, e.g. an action's status): its newest value counts


class Accounting:
    """Per-topic counts of a recording: received (the writer's counts), lost, gaps, and what the
    publishers reported as published (``on_diagnostics``)."""

    def __init__(self, mcap):
        self.mcap = mcap
        self.topics: dict[str, TopicAccount] = {}
        self.reports: dict[tuple[str, str], dict[str, int]] = {}  # publisher -> topic -> published
        self.final: dict[tuple[str, str], bool] = {}  # publisher -> its newest report was its final one
        self._last_seq: dict[tuple[str, str], int] = {}

    def add(self, topic: str) -> TopicAccount:
        return self.topics.setdefault(topic, TopicAccount())

    def on_lost(self, topic: str, info) -> None:
        self.add(topic).lost_in_transport = int(info.total_count)

    def on_sequence(self, topic: str, channel: str, seq: int) -> None:
        acc, key = self.add(topic), (topic, channel)
        last = self._last_seq.get(key)
        if last is not None:
            if seq > last + 1:
                acc.sequence_gaps += seq - last - 1
            elif seq <= last:
                acc.sequence_resets += 1
        self._last_seq[key] = seq

    def on_diagnostics(self, msg) -> None:
        final = reported_final(msg)
        for who, counts in reported_published(msg).items():
            self.reports.setdefault(who, {}).update(counts)
            self.final[who] = who in final

    def counted_finally(self, topic: str) -> bool | None:
        """Whether every publisher that counts ``topic`` sent its final count (None: none counts it)."""
        finals = [self.final.get(who, False) for who, counts in self.reports.items() if topic in counts]
        return all(finals) if finals else None

    def published(self) -> dict[str, int]:
        """Topic -> messages published, summed over the publishers that report it."""
        out: dict[str, int] = {}
        for counts in self.reports.values():
            for t, n in counts.items():
                out[t] = out.get(t, 0) + n
        return out

    def summary(self, wanted) -> dict[str, dict]:
        """Topic -> received, published (None: no publisher reports it), missed, lost_in_transport,
        sequence_gaps; for every recorded topic and every wanted topic a publisher reported."""
        received = dict(self.mcap.counts)
        published = self.published()
        names = sorted(set(received) | {t for t in published if wanted(t)} | set(self.topics))
        out = {}
        for t in names:
            acc = self.topics.get(t, TopicAccount())
            got, pub = received.get(t, 0), published.get(t)
            # a latched topic's writer keeps its newest value only: one it replaced before delivery is
            # not missed (reported as lost_in_transport all the same)
            lost = 0 if acc.latched else acc.lost_in_transport
            missed = max(pub - got, lost) if pub is not None else max(lost, acc.sequence_gaps)
            final = self.counted_finally(t)
            complete = "false" if missed > 0 else ("true" if final else "unknown")
            out[t] = {"received": got, "published": pub, "missed": max(0, missed),
                      "lost_in_transport": acc.lost_in_transport, "sequence_gaps": acc.sequence_gaps,
                      "final_count": final, "complete": complete}
        return out


def metadata(summary: dict[str, dict]) -> dict[str, str]:
    """The MCAP metadata of a summary: complete, missed_total and <topic>.<count> per topic."""
    missed = sum(c["missed"] for c in summary.values())
    counted = [c for c in summary.values() if c["final_count"] is not None]
    known = bool(counted) and all(c["final_count"] for c in counted)
    out = {"complete": "false" if missed else ("true" if known else "unknown"), "missed_total": str(missed),
           "not_final": ",".join(t for t, c in summary.items() if c["final_count"] is False)}
    for t, c in summary.items():
        for k, v in c.items():
            if k != "final_count":
                out[f"{t}.{k}"] = "unknown" if v is None else str(v)
    return out


def describe(summary: dict[str, dict]) -> tuple[str, str | None]:
    """(the per-topic line ``topic received/published``, the missed line or None)."""
    counts = ", ".join(f"{t} {c['received']}/{'?' if c['published'] is None else c['published']}"
                       for t, c in summary.items())
    missed = [f"{t} missed {c['missed']}" + (f" of {c['published']}" if c["published"] is not None else "")
              + (f" (lost in transport {c['lost_in_transport']})" if c["lost_in_transport"] else "")
              + (f" (sequence gaps {c['sequence_gaps']})" if c["sequence_gaps"] else "")
              for t, c in summary.items() if c["missed"]]
    return counts, ("; ".join(missed) if missed else None)


def check_chunk_size_kib(value) -> int:
    """``--chunk-size-kib`` checked against :data:`CHUNK_SIZE_KIB` (a chunk is what a kill loses)."""
    lo, hi = CHUNK_SIZE_KIB
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise RacecarError(f"--chunk-size-kib {value!r}: allowed an integer from {lo} to {hi} KiB "
                           f"(a killed recorder loses at most one chunk; default {DEFAULT_CHUNK_SIZE_KIB})")
    return value


class BagRecorder(Node):
    """The recorder node (module docstring). A write the disk refuses stops it at once: an ERROR
    line and a /diagnostics status name the file and the reason, ``failure`` is set (run_node
    then closes it and exits 1), and :meth:`close` prints the accounting as for any stop."""

    def __init__(self, path: str, topics=None, chunk_size: int = DEFAULT_CHUNK_SIZE_KIB * 1024,
                 log_time: str = "receive", **kwargs):
        lo, hi = (k * 1024 for k in CHUNK_SIZE_KIB)
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or not lo <= chunk_size <= hi:
            raise RacecarError(f"chunk_size {chunk_size!r} bytes: allowed an integer from {lo} to {hi}")
        mcap = McapRecorder(path, chunk_size=chunk_size)  # a FIFO, device or raw log is refused here
        super().__init__("recorder", **kwargs)
        self.log_time = log_time  # "receive" | "header"
        self.patterns = list(topics) if topics else ["*"]
        self.failure: str | None = None  # the reason the recording stopped (a refused write)
        self._status = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name, qos_for(DIAGNOSTICS))
        self.mcap = BackgroundWriter(mcap, "recorder-writer", on_error=self._write_failed)
        self.path = path
        self.accounting = Accounting(self.mcap)
        self._subs = {}
        self.handled = 0  # callbacks run (messages written, reports read): drain() watches it
        # the publishers' delivery reports (what they published), whether /diagnostics is recorded or not
        self.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_diagnostics,
                                 qos(Delivery(reliable=True, depth=1000)))
        # the writers each recorded topic's reader matched, on /diagnostics (<topic>.writers): a replay
        # confirms from this side that its writer is matched (--confirmed-by), not only from its own
        self.delivery = DeliveryReport(self)
        self.delivery.publish_on_match()
        self._discovery = self.create_timer(0.2, self.discover)
        self.discover()
        self.get_logger().info(f"recording {' '.join(self.patterns)} to {path}")

    def _write_failed(self, e: Exception) -> None:
        """The writer thread's first refused write: say it at once (log, /diagnostics) and stop."""
        self.failure = str(e)
        self.get_logger().error(f"recording stopped: {e}")
        st = DiagnosticStatus(level=DiagnosticStatus.ERROR, name=f"{self.get_fully_qualified_name()}: recording",
                              hardware_id=str(self.path), message=f"writing {self.path} failed: {e}",
                              values=[KeyValue(key="path", value=str(self.path)),
                                      KeyValue(key="error", value=str(getattr(self.mcap.mcap, "error", "") or e))])
        self._status.publish(DiagnosticArray(header=Header(stamp=self.get_clock().now().to_msg()), status=[st]))

    def _on_diagnostics(self, msg) -> None:
        self.handled += 1
        self.accounting.on_diagnostics(msg)

    def _wanted(self, topic: str) -> bool:
        return topic not in NOT_RECORDED and any(fnmatch.fnmatchcase(topic, p) for p in self.patterns)

    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not self._wanted(topic) or not types:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            try:
                cls = interface_class(types[0])
            except ValueError as e:
                self.get_logger().warn(f"not recording {topic}: {e}")
                self._subs[topic] = None
                continue
            latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            # reliable topics: KEEP_ALL, so a busy recorder slows the writer instead of losing samples
            delivery = Delivery(reliable=reliable, keep_all=reliable, depth=10000, latched=latched)
            self.mcap.add_topic(topic, types[0])
            self.accounting.add(topic).latched = latched
            events = SubscriptionEventCallbacks(message_lost=lambda info, t=topic: self.accounting.on_lost(t, info))
            self._subs[topic] = self.create_subscription(cls, topic, self._writer(topic, cls, types[0]), qos(delivery),
                                                         raw=True, event_callbacks=events)
            self.delivery.listen(topic, self._subs[topic])
            self.get_logger().info(f"recording {topic} ({types[0]})")

    def _writer(self, topic: str, cls, type_name: str):
        """The callback of a raw subscription: queue the CDR bytes of the message and of those
        queued behind it (log time: receive or header stamp), and follow the messages' counter if
        their type has one."""
        stamped = self.log_time == "header" and next(iter(cls.get_fields_and_field_types().items()), None) == \
            ("header", "std_msgs/Header")
        seq_fields = SEQUENCED.get(type_name)

        def write(data: bytes) -> None:
            batch = [data] + take_pending(self._subs[topic])
            self.handled += len(batch)
            now = time.time_ns()
            for d in batch:
                self.mcap.write(topic, d, header_ns(d) if stamped else now)
                if seq_fields is not None:
                    m = deserialize_message(d, cls)
                    self.accounting.on_sequence(topic, getattr(m, seq_fields[1]), int(getattr(m, seq_fields[0])))
        return write

    @property
    def counts(self) -> dict[str, int]:
        return dict(self.mcap.counts)

    def summary(self) -> dict[str, dict]:
        """Per topic: received, published (as its publishers reported; None: unknown), missed, ..."""
        return self.accounting.summary(self._wanted)

    def drain(self, quiet_s: float = 0.2, limit_s: float = 10.0) -> int:
        """Take what the transport has already received and acknowledged but no callback has handled
        yet (a stop request ends the spinning with messages still queued: they would be lost), until
        nothing came for ``quiet_s`` (at most ``limit_s``). Returns the callbacks run."""
        if not self.context.ok():
            return 0
        from rclpy.executors import SingleThreadedExecutor

        self._discovery.cancel()  # no new subscriptions now (and its wake-ups are not messages)
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self)
        start, deadline = self.handled, time.monotonic() + limit_s
        seen, changed = start, time.monotonic()
        try:
            while time.monotonic() < deadline and time.monotonic() - changed < quiet_s:
                executor.spin_once(timeout_sec=quiet_s / 4)
                if self.handled != seen:
                    seen, changed = self.handled, time.monotonic()
        finally:
            executor.remove_node(self)
            executor.shutdown(timeout_sec=1.0)
        return self.handled - start

    def close(self) -> None:
        """Take what is still queued, write the accounting (metadata), finish the file, log the
        counts and what was missed."""
        if self.mcap.closed:
            return
        drained = self.drain() if self.failure is None else 0  # after a refused write nothing more is written
        if drained:
            self.get_logger().info(f"{drained} messages received before the stop were still queued: written")
        summary = self.summary()
        meta = metadata(summary)
        self.mcap.add_metadata(METADATA_NAME, meta)
        self.mcap.close()
        counts, missed = describe(summary)
        log = self.get_logger()
        if self.mcap.failed:
            self.failure = self.failure or str(self.mcap.error)
            log.error(f"recording FAILED: {self.failure}; lost: the unfinished chunk and {self.mcap.failed - 1} "
                      "later writes")
            self._status.wait_for_all_acked(Duration(seconds=2.0))  # the /diagnostics ERROR reaches its readers
        log.info(f"recording finished: {self.path} ({sum(self.mcap.counts.values())} messages received); per topic "
                 f"received/published: {counts or 'none'}")
        if missed or self.mcap.failed:
            log.warn(f"recording INCOMPLETE: {missed or 'the disk refused the writes (above)'}")
        elif meta["complete"] == "true":
            log.info("recording complete: no message missed (compared with every publisher's final count)")
        else:
            why = (f"no final count from the publishers of {meta['not_final']} (a count that is not final may be "
                   "stale)") if meta["not_final"] else "no publisher reported a count"
            log.warn(f"recording completeness unknown: {why}; no missed message found in the counts it had")


def header_ns(cdr: bytes) -> int:
    """The header stamp [ns] of a serialized message whose first field is std_msgs/Header (CDR:
    4 bytes encapsulation, then int32 sec, uint32 nanosec); receive time when it is 0 or unreadable."""
    try:
        sec, nsec = struct.unpack_from("<iI" if cdr[1] & 1 else ">iI", cdr, 4)
    except (struct.error, IndexError):
        return time.time_ns()
    ns = sec * 1_000_000_000 + nsec
    return ns if ns > 0 else time.time_ns()


def _parser() -> argparse.ArgumentParser:
    """The recorder's own arguments (those before --ros-args)."""
    ap = argparse.ArgumentParser(prog="recorder", description=__doc__.splitlines()[0])
    ap.add_argument("mcap", help="output file")
    ap.add_argument("--topics", nargs="+", help="topic names or glob patterns (default: all)")
    ap.add_argument("--chunk-size-kib", type=int, default=DEFAULT_CHUNK_SIZE_KIB,
                    help=f"MCAP chunk size, KiB ({CHUNK_SIZE_KIB[0]} to {CHUNK_SIZE_KIB[1]}); a killed recorder "
                    "loses at most the last chunk")
    ap.add_argument("--log-time", choices=("receive", "header"), default="receive", help="MCAP log time: the "
                    "time of receipt (default) or the header stamp (the source's clock, e.g. the logger bridge's)")
    return ap


def _recorder(args) -> BagRecorder:
    """The recorder of the parsed arguments; a bad chunk size or output file is a RacecarError
    (run_node: ``recorder: error: ...``, exit 1)."""
    check_chunk_size_kib(args.chunk_size_kib)
    check_output(args.mcap, magic=MCAP_MAGIC)
    return BagRecorder(args.mcap, args.topics, args.chunk_size_kib * 1024, args.log_time)


main = node_main(_recorder, parser=_parser)


if __name__ == "__main__":
    sys.exit(main())
