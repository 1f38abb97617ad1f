"""replay: publish a recorded MCAP log back onto the graph with its original timing.

    replay LOG [--rate 1.0] [--order log|file] [--topics /racecar/battery ...] [--no-clock | --clock-hz HZ]
               [--start-s 0] [--wait-for TOPIC ... [--min-subscribers 1] [--wait-timeout-s 30]]
               [--wait-for-readers TOPIC=N ...] [--confirmed-by TOPIC=N ...] [--allow-truncated] [--gap-limit-s 10] [--skip-gaps]

LOG is an MCAP file or a rosbag2 folder (metadata.yaml and its .mcap files, read in the order the
metadata lists them). Messages go out as raw CDR (nothing is re-encoded), spaced as recorded
divided by --rate (0 = as fast as the subscribers take them), in log-time order (``--order log``,
the default) or in the order they appear in the file (``--order file``: what the logger wrote, so
samples that arrived out of order reach the subscribers out of order, as they did live; pacing
and /clock follow the latest log time so far, and a message behind it goes at once). /clock is
published from the log time unless --no-clock (or the log has its own /clock): before every
message, or with ``--clock-hz HZ`` (as ``ros2 bag play --clock HZ``) whenever the log time moved
1/HZ s since the last one, and once more at the end with the last log time; it is lossless
(reliable KEEP_ALL, like the data) when the rate is 0 or the replay waits for readers. A measured
voltage log (BatteryState / VoltageSamples) then drives filter_node exactly as the live logger
bridge would. The log is streamed (memory bounded by a chunk, whatever its length) after one
reading-through that refuses a damaged or truncated file (one line: file, record or topic, byte
offset; exit 2) before anything is published; ``--allow-truncated`` replays what comes before the
damage. Channels of a type not available here are skipped and counted (a note names them, with
the ``--topics`` that replays the rest); foreign (non-ROS 2) files are refused with the reason. A
log-time gap longer than ``--gap-limit-s`` is noted (``replay: note:`` on stderr, with how long
the replay will wait); ``--skip-gaps`` sends the next message at once instead. A progress line
(``replay: progress:``) every 10 s.

Delivery: reliable KEEP_ALL publishers, so a slow reader slows the replay instead of losing
messages. At --rate 0 the messages go out back to back, without sleeps: the writer's history
(10000 per topic) and each reader's queue are the burst, and the suite's readers take what is
queued in one callback (nodes.infra.recording.take_pending), so in the common case no publish waits.
Only when a reader's queue is full (Fast DDS keeps at most 5000 untaken samples per reader) does
a publish block: the samples it refused are sent again after the writer's next heartbeat, and a
publish that still finds the history full after Fast DDS's blocking time (100 ms) is retried
(counted in ``retries``; never a hole). Waiting for the acknowledgements after every burst
instead was measured slower: a reader acknowledges on a heartbeat, due every 3 s when no data
flows. The replay's line says how fast it went (messages/s, times the log's real time).
With --wait-for, the replay starts once each named topic has --min-subscribers matched to this
replay's publisher (the sending side's count, not the graph's), and stops when one falls below
that mid-stream (a subscriber died or left). --wait-for-readers TOPIC=N waits for N readers
matched by TOPIC's sender: this replay's publisher for a replayed topic, else the matched count
(``<topic>.subscribers``) the topic's publisher reports on /diagnostics (e.g. filter_node's for
the voltage estimates), so the readers of what the replay causes are confirmed too
(docs/handoffs.md). --confirmed-by TOPIC=N waits until N readers of the replayed TOPIC report
on /diagnostics that they matched its writer (``<topic>.writers``, filter_node's inputs) and the
writer has matched every reader the graph shows, those N among them: either side's match can come
first, and a volatile reader never gets what was sent before the writer matched it (a note on
stderr says who was waited for). The per-topic counts go to /diagnostics (nodes.infra.delivery; 1 Hz, and a final
one at the end) for recorders to compare with.

Exit codes: 0 = every message published and acknowledged by every reliable reader; 2 = bad input
(the file, an argument: one line naming it); 3 = not delivered: a --wait-for topic lost its
subscribers mid-stream, a reader acknowledged nothing, or a publish was given up (one line with
how many messages had been published); 130 = stopped by SIGINT/SIGTERM before the end.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from racecar_sim_ros.logs.mcap_io import ORDERS, McapFormatError, check_ros2, open_files, read_messages
from racecar_sim_ros.logs.stamps import ns_to_stamp
from racecar_sim_ros.logs.topics import CLOCK, LOSSLESS, relocate
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes.infra import runner as _runner
from racecar_sim_ros.nodes.infra.conversions import InterfaceTypeError, interface_class
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport, reported_key, reporting_node, use_short_lease
from racecar_sim_ros.nodes.infra.qos import graph_readers, qos, qos_for

#: subscriber counts are checked every this many messages (and while a publish waits)
CHECK_EVERY = 100
#: the delivery report on /diagnostics while replaying [s]
REPORT_PERIOD_S = 1.0
#: a progress line while replaying, every this long [s]
PROGRESS_S = 10.0
#: a log-time gap longer than this is noted (and with --skip-gaps skipped) [s]
GAP_LIMIT_S = 10.0
#: at most this many gaps are noted
MAX_GAP_NOTES = 10
#: with --wait-for: the subscriber counts on every replayed topic hold still this long before the start [s]
SETTLE_S = 0.5


class DeliveryError(RacecarError):
    """The replay could not deliver the log: a subscriber left, nothing was acknowledged, a publish
    was given up. The message says how many messages were published before."""


def check_number(name: str, value: float, lo: float = 0.0, lo_open: bool = False, hint: str = "") -> float:
    """``value`` if it is a finite number >= lo (> lo when ``lo_open``), else ValueError naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} {value!r}: not a number") from None
    if not math.isfinite(v) or v < lo or (lo_open and v == lo):
        raise ValueError(f"{name} {value!r}: must be a finite number {'>' if lo_open else '>='} {lo:g}{hint}")
    return v


class Replayer(Node):
    """Publishes the messages of one MCAP log (file or rosbag2 folder); call :meth:`run`, then
    :meth:`finish`."""

    def __init__(self, path: str, rate: float = 1.0, topics=None, clock: bool = True, start_s: float = 0.0,
                 allow_truncated: bool = False, order: str = "log", lossless_clock: bool | None = None,
                 gap_limit_s: float = GAP_LIMIT_S, skip_gaps: bool = False, note=None, progress=None,
                 clock_hz: float = 0.0, **kwargs):
        super().__init__("replay", **kwargs)
        clock_hz = check_number("--clock-hz", clock_hz, hint=" (0 = a /clock before every message)")
        self.clock_period_ns = int(round(1e9 / clock_hz)) if clock_hz > 0 else 0
        rate = check_number("--rate", rate, hint=" (0 = as fast as the subscribers take it)")
        start_s = check_number("--start-s", start_s)
        self.gap_limit_s = check_number("--gap-limit-s", gap_limit_s, lo_open=True)
        if order not in ORDERS:
            raise ValueError(f"--order {order!r}: allowed {' | '.join(ORDERS)}")
        self.path, self.rate, self.start_s, self.order = path, rate, start_s, order
        self.skip_gaps, self.allow_truncated = skip_gaps, allow_truncated
        self._note = note or (lambda text: None)
        self._progress = progress
        # read through once first (keeping nothing): a damaged file is refused before anything is published
        self.readers = open_files(path, allow_truncated, self._note)
        for r in self.readers:
            r.scan()
        types, counts = self._channels(topics)
        if not counts or not sum(counts.values()):
            raise McapFormatError(f"{path}: no messages" + (f" on {', '.join(topics)}" if topics else ""))
        self.total = sum(counts.values())  # messages on the replayed topics
        first = min(r.first_ns for r in self.readers if r.first_ns is not None)
        last = max(r.last_ns for r in self.readers if r.last_ns is not None)
        self.t_skip = first + int(round(start_s * 1e9))
        if self.t_skip > last:
            raise McapFormatError(f"{path}: no messages after --start-s {start_s:g}")
        # KEEP_ALL + reliable: the replay waits for slow readers (flow control) instead of dropping
        lossless = qos(LOSSLESS)
        self.delivery = DeliveryReport(self)
        self.pubs, self.names = {}, {}  # recorded topic -> publisher, and its name on the graph
        for topic, (cls, _) in types.items():
            pub = self.create_publisher(cls, relocate(topic, self.get_namespace()), lossless)
            self.pubs[topic], self.names[topic] = pub, pub.topic_name
            self.delivery.track(pub.topic_name, pub, lambda t=topic: self.sent[t])
        self.clock = clock and CLOCK.name not in self.pubs
        self._clock_pub = None
        if self.clock:
            from rosgraph_msgs.msg import Clock
            self._clock_msg = Clock()
            # lossless (like the data) when the replay goes as fast as the readers take it or waits for them
            lossless_clock = rate == 0 if lossless_clock is None else lossless_clock
            self._clock_pub = self.create_publisher(Clock, CLOCK.name,
                                                    qos(LOSSLESS) if lossless_clock else qos_for(CLOCK))
            self.delivery.track(CLOCK.name, self._clock_pub, lambda: self.clocks)
        self.sent = {t: 0 for t in self.pubs}  # published per recorded topic
        self.clocks = 0  # /clock messages published
        self.retries = 0  # publishes repeated while a reader's queue was full
        self.wall_s = 0.0  # publishing time of run() [s]
        self.span_ns = 0  # log time the published messages span
        self.published = 0  # messages of the log published so far
        self.gaps: list[tuple[int, float]] = []  # (message index, gap [s]) of gaps over gap_limit_s
        self.stopped = False  # run() ended early on a stop request
        self.watch: dict[str, object] = {}  # --wait-for topic -> publisher, checked against min_subscribers
        self.min_subscribers = 1
        self.reported_matched: dict[str, dict] = {}  # topic -> its senders' reported matched readers
        self.reported_writers: dict[str, dict] = {}  # topic -> its readers' reported matched writers
        self._diag_sub = None

    def matched_readers(self, topic: str) -> int:
        """Readers matched by ``topic``'s sender: this replay's publisher, else what the topic's
        publishers last reported on /diagnostics (0 before a report)."""
        pub = self._clock_pub if topic == CLOCK.name and self._clock_pub is not None else self._publisher(topic)
        if pub is not None:
            return pub.get_subscription_count()
        return max(self.reported_matched.get(topic, {}).values(), default=0)

    def _confirmers(self, topic: str) -> set[str]:
        """The nodes (fully qualified) that reported on /diagnostics a matched writer of ``topic``
        (``<topic>.writers``)."""
        return {reporting_node(name) for (name, _), n in self.reported_writers.get(topic, {}).items() if n >= 1}

    def matched_both_ways(self, topic: str, n: int) -> bool:
        """At least ``n`` readers of ``topic`` reported a matched writer, the graph shows each of them
        subscribed, and this replay's writer has matched as many readers as the graph shows
        (qos.graph_readers). The race this closes, which CI's failure fits (filter_node
        missing 0.77 s of samples, the recorder beside it none): the writer matched the recorder
        and the Foxglove bridge (2 = --min-subscribers) before filter_node, whose reader had
        already matched the writer (so it confirmed), and what was sent meanwhile never reached it."""
        pub = self._publisher(topic)
        confirmers = self._confirmers(topic)
        graph = graph_readers(self, pub.topic_name)
        return len(confirmers) >= n and confirmers <= set(graph) and pub.get_subscription_count() >= len(graph)

    def confirmation_line(self, topic: str) -> str:
        """Who the replay waited for on ``topic``: its writer's matched count, the graph's readers,
        and which of them confirmed."""
        pub = self._publisher(topic)
        graph = graph_readers(self, pub.topic_name)
        return (f"{pub.topic_name}: writer matched {pub.get_subscription_count()} reader(s); the graph shows "
                f"{len(graph)} ({', '.join(sorted(graph)) or 'none'}); confirmed by "
                f"{', '.join(sorted(self._confirmers(topic))) or 'none'}")

    def _listen_for_matches(self, topics, confirmed=()) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from racecar_sim_ros.logs.topics import DIAGNOSTICS

        def on_diag(arr) -> None:
            for t in topics:
                self.reported_matched.setdefault(t, {}).update(reported_key(arr, t, "subscribers"))
            for t in confirmed:
                self.reported_writers.setdefault(t, {}).update(reported_key(arr, t, "writers"))
        if self._diag_sub is None and (topics or confirmed):
            self._diag_sub = self.create_subscription(DiagnosticArray, DIAGNOSTICS.name, on_diag, qos_for(DIAGNOSTICS))

    def _channels(self, topics) -> tuple[dict, dict[str, int]]:
        """({topic: (message class, type)}, {topic: messages}) of the topics to replay. Channels of a
        type that is not available here are skipped, counted in ``skipped`` and noted once."""
        wanted = set(topics) if topics else None
        types: dict = {}
        counts: dict[str, int] = {}
        self.skipped: dict[str, tuple[str, int]] = {}  # topic -> (type, messages) not replayed
        for r in self.readers:
            for ch in r.channels.values():
                if wanted is not None and ch.topic not in wanted:
                    continue
                check_ros2(ch, r.path)
                if ch.topic in self.skipped:
                    self.skipped[ch.topic] = (ch.type_name, self.skipped[ch.topic][1] + ch.count)
                    continue
                if ch.topic not in types:
                    try:
                        types[ch.topic] = (interface_class(ch.type_name), ch.type_name)
                    except InterfaceTypeError:
                        self.skipped[ch.topic] = (ch.type_name, ch.count)
                        continue
                counts[ch.topic] = counts.get(ch.topic, 0) + ch.count
        if self.skipped and not types:
            raise McapFormatError(f"{self.path}: no topic of a type available here: " + ", ".join(
                f"{t} ({ty}, {n} messages)" for t, (ty, n) in self.skipped.items()) + " (package not installed or built)")
        if self.skipped:
            self._note(f"{self.path}: skipping " + ", ".join(f"{t} ({ty}, {n} messages)" for t, (ty, n) in
                                                             self.skipped.items())
                       + ": type not available here (package not installed or built)"
                       + (f"; --topics {' '.join(types)} replays the others without this note" if types else ""))
        return types, counts

    def _publisher(self, topic: str):
        """The publisher of ``topic`` as named on the graph (or as recorded)."""
        if topic in self.pubs:
            return self.pubs[topic]
        return next((p for p in self.pubs.values() if p.topic_name == topic), None)

    def wait_for_subscribers(self, topics, timeout_s: float, n: int = 1, stop=None, readers=None,
                             confirmed=None) -> bool:
        """Wait until every topic in ``topics`` that is replayed has ``n`` subscribers (e.g. the
        filter node and a recorder, which subscribes once it has seen this publisher). Those topics
        are then watched: :meth:`run` stops when one falls below ``n``. Then, for a moment (at most
        2 s), until every subscriber the graph shows on any replayed topic is matched and their
        counts held still for SETTLE_S (a recorder subscribes to every topic it discovered); not
        when ``topics`` and ``readers`` name every replayed topic (the senders' counts say it all).
        ``readers``: {topic: count} of readers matched by each topic's sender to wait for too
        (:meth:`matched_readers`; not watched). ``confirmed``: {topic: count} of readers that must
        report on /diagnostics having matched a writer of the topic (``<topic>.writers``), and this replay's
        writer must have matched every reader the graph shows, those among them
        (:meth:`matched_both_ways`): either side's count can come first, and what is sent before
        the writer matched a reader never reaches it."""
        import rclpy

        self.min_subscribers = n
        want = {t: p for t in topics if (p := self._publisher(t)) is not None}
        readers = dict(readers or {})
        confirmed = {t: c for t, c in (confirmed or {}).items() if self._publisher(t) is not None}  # replayed ones
        self._listen_for_matches([t for t in readers if self._publisher(t) is None and t != CLOCK.name], confirmed)
        deadline = time.monotonic() + timeout_s
        ok = False
        while not (stop is not None and stop()):
            ok = all(p.get_subscription_count() >= n for p in want.values()) and \
                all(self.matched_readers(t) >= c for t, c in readers.items()) and \
                all(self.matched_both_ways(t, c) for t, c in confirmed.items())
            if ok or time.monotonic() > deadline:
                break
            rclpy.spin_once(self, timeout_sec=0.05)  # the senders' delivery reports
        for t in confirmed:
            self._note(self.confirmation_line(t))
        self.watch = {t: p for t, p in want.items() if p.get_subscription_count() >= n}
        if self._diag_sub is not None:
            self.destroy_subscription(self._diag_sub)
            self._diag_sub = None
        named = set(want) | set(readers)
        if not all(t in named for t in [*self.pubs, *([CLOCK.name] if self._clock_pub is not None else [])]):
            self._wait_matched(min(2.0, timeout_s), stop)  # readers of a topic nobody named: the graph's word
        return ok

    def _wait_matched(self, timeout_s: float, stop=None) -> None:
        """Until every subscriber the graph shows on a replayed topic is matched, and those counts
        held still for SETTLE_S (a recorder subscribes to what it discovered every 0.2 s)."""
        pubs = list(self.pubs.values()) + ([self._clock_pub] if self._clock_pub is not None else [])
        deadline = time.monotonic() + timeout_s
        seen, since = None, time.monotonic()
        while time.monotonic() < deadline and not (stop is not None and stop()):
            graph = [self.count_subscribers(p.topic_name) for p in pubs]
            if graph != seen:
                seen, since = graph, time.monotonic()
            matched = all(p.get_subscription_count() >= g for p, g in zip(pubs, graph))
            if matched and time.monotonic() - since >= SETTLE_S:
                return
            time.sleep(0.02)

    def check_subscribers(self) -> None:
        """DeliveryError when a watched topic has fewer than ``min_subscribers`` subscribers."""
        for topic, pub in self.watch.items():
            c = pub.get_subscription_count()
            if c < self.min_subscribers:
                raise DeliveryError(
                    f"{topic}: {c} subscriber(s) left of the {self.min_subscribers} required (--min-subscribers) "
                    f"after {self.published} of {self.total} messages were published; replay stopped")

    def run(self, stop=None) -> int:
        """Publish every message (pacing by log time / rate); returns the number published.
        DeliveryError when a watched topic loses its subscribers; ``stopped`` after a stop request."""
        wall0 = last_report = last_progress = time.monotonic()
        paced, publish, pubs, names, sent = self.rate > 0, self._publish, self.pubs, self.names, self.sent
        clock_pub, clock_msg = (self._clock_pub, self._clock_msg) if self.clock else (None, None)
        t_skip, gap_ns = self.t_skip, int(self.gap_limit_s * 1e9)
        t0_log = latest = None  # the latest log time so far: pacing and /clock never go back
        clock_ns, clock_period_ns = None, self.clock_period_ns  # the last /clock sent, and its spacing
        shift = 0  # log time of the gaps skipped [ns]
        k = 0
        try:
            for m in read_messages(self.path, topics=list(pubs), allow_truncated=self.allow_truncated,
                                   order=self.order, readers=self.readers):
                if m.log_time_ns < t_skip:
                    continue
                if stop is not None and stop():
                    self.stopped = True
                    break
                if t0_log is None:
                    t0_log = latest = m.log_time_ns
                if m.log_time_ns > latest:
                    if m.log_time_ns - latest > gap_ns:
                        shift += self._gap(k, m, latest)
                    latest = m.log_time_ns
                if paced and not self._pace(wall0 + (latest - t0_log - shift) * 1e-9 / self.rate, stop):
                    self.stopped = True
                    break
                if paced or k % CHECK_EVERY == 0:  # paced: every message (cheap at a paced rate)
                    self.check_subscribers()
                    now = time.monotonic()
                    if now - last_report >= REPORT_PERIOD_S:
                        last_report = now
                        self.delivery.publish()
                    if self._progress is not None and now - last_progress >= PROGRESS_S:
                        last_progress = now
                        self._progress(self.progress_line(k, latest - t0_log))
                if clock_pub is not None and (clock_ns is None or latest - clock_ns >= clock_period_ns):
                    clock_ns = latest
                    ns_to_stamp(latest, clock_msg.clock)
                    if not publish(clock_pub, CLOCK.name, clock_msg, stop):
                        self.stopped = True
                        break
                    self.clocks += 1
                if not publish(pubs[m.topic], names[m.topic], m.data, stop):
                    self.stopped = True
                    break
                sent[m.topic] += 1
                k += 1
                self.published = k
                self.span_ns = latest - t0_log
            if clock_pub is not None and clock_ns is not None and clock_ns != latest and not self.stopped:
                ns_to_stamp(latest, clock_msg.clock)  # a throttled /clock ends at the last log time
                if publish(clock_pub, CLOCK.name, clock_msg, stop):
                    self.clocks += 1
        finally:
            self.wall_s = time.monotonic() - wall0
        return self.published

    def _gap(self, k: int, m, latest: int) -> int:
        """Note a log-time gap over ``gap_limit_s`` before message ``k``; returns the log time to
        skip [ns] (all of it with ``skip_gaps``, else 0)."""
        gap_ns = m.log_time_ns - latest
        self.gaps.append((k, gap_ns * 1e-9))
        if self.rate > 0 and len(self.gaps) <= MAX_GAP_NOTES:
            what = ("skipped (--skip-gaps)" if self.skip_gaps else
                    f"waiting {gap_ns * 1e-9 / self.rate:.6g} s (--skip-gaps skips gaps over --gap-limit-s "
                    f"{self.gap_limit_s:g} s)")
            self._note(f"log-time gap of {gap_ns * 1e-9:.6g} s before message {k + 1} ({m.topic}): {what}"
                       + ("; further gaps are not noted" if len(self.gaps) == MAX_GAP_NOTES else ""))
        return gap_ns if self.skip_gaps else 0

    def progress_line(self, k: int, span_ns: int) -> str:
        """How far run() is: messages published of the total, log time covered."""
        return (f"{k} of {self.total} messages ({100.0 * k / max(self.total, 1):.0f} %), "
                f"{span_ns * 1e-9:.1f} s of log time")

    def log_span_s(self) -> float:
        """The log time the replayed messages span [s] (the replay's real time at --rate 1)."""
        return self.span_ns * 1e-9

    def rate_line(self) -> str:
        """How fast run() went: messages/s and times the log's real time."""
        wall = max(self.wall_s, 1e-9)
        return (f"{self.published / wall:.0f} messages/s, {self.log_span_s() / wall:.2f} x the log's real time "
                f"({self.log_span_s():.2f} s of log in {self.wall_s:.2f} s)")

    def _pace(self, due: float, stop) -> bool:
        """Sleep until ``due`` (monotonic) in short naps; False when a stop was requested."""
        while time.monotonic() < due:  # in short naps: a stop request ends a long gap too
            if stop is not None and stop():
                return False
            time.sleep(min(0.1, max(0.0, due - time.monotonic())))
        return True

    def finish(self, timeout_s: float) -> None:
        """After :meth:`run`: wait until every reliable reader has acknowledged everything, check
        the watched topics once more, send the final delivery report. DeliveryError when a reader
        acknowledged nothing within ``timeout_s`` or a watched topic lost its subscribers."""
        everyone = [(self.names[t], p) for t, p in self.pubs.items()]
        if self._clock_pub is not None:
            everyone.append((CLOCK.name, self._clock_pub))
        slow = [name for name, p in everyone if not self._acked(p, timeout_s)]
        self.check_subscribers()  # a reader that died at the end: dropped while we waited
        self.delivery.publish(final=True)
        self.delivery.wait_for_acked(min(2.0, timeout_s))
        if slow:
            raise DeliveryError(f"{', '.join(slow)}: not every subscriber acknowledged within {timeout_s:g} s "
                                f"after all {self.published} messages were published")

    @staticmethod
    def _acked(pub, timeout_s: float) -> bool:
        from rclpy.duration import Duration

        return pub.wait_for_all_acked(Duration(seconds=timeout_s))

    def wait_for_acks(self, timeout_s: float) -> bool:
        """True when every reliable reader acknowledged everything published within ``timeout_s``."""
        return all(self._acked(p, timeout_s) for p in self.pubs.values())

    def _publish(self, pub, name: str, data, stop=None, give_up_s: float = 30.0) -> bool:
        """Publish; while a reliable reader's queue is full (KEEP_ALL blocks, then rcl reports a
        failure), wait and retry: the log is replayed more slowly, never with holes. A watched
        topic losing its subscribers meanwhile, or ``give_up_s`` without progress, is a DeliveryError;
        False (not published) when a stop was requested meanwhile."""
        deadline = None
        while True:
            try:
                pub.publish(data)
                return True
            except Exception as e:  # rclpy RCLError "cannot publish data"
                now = time.monotonic()
                deadline = deadline or now + give_up_s
                self.check_subscribers()
                if stop is not None and stop():
                    return False
                if now > deadline:
                    self.delivery.not_delivered(name)
                    raise DeliveryError(f"{name}: a subscriber took nothing for {give_up_s:g} s after "
                                        f"{self.published} of {self.total} messages were published "
                                        f"({str(e).split(',')[0]}); replay stopped")
                self.retries += 1
                time.sleep(0.005)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    ap.add_argument("mcap", help="recorded log: an MCAP file (ROS 2 profile) or a rosbag2 folder")
    ap.add_argument("--rate", default="1.0", help="playback speed factor, finite >= 0 (0 = as fast as the "
                    "subscribers take it)")
    ap.add_argument("--order", choices=ORDERS, default="log", help="log: by log time (default); file: as the "
                    "messages appear in the file (out-of-order arrivals stay out of order)")
    ap.add_argument("--topics", nargs="+", help="replay only these topics")
    ap.add_argument("--no-clock", action="store_true", help="do not publish /clock from the log time")
    ap.add_argument("--clock-hz", default="0", help="publish /clock whenever the log time moved 1/HZ s (and at "
                    "the end), as `ros2 bag play --clock HZ`; 0 = before every message (default)")
    ap.add_argument("--start-s", default="0", help="skip the first seconds of the log")
    ap.add_argument("--wait-for", nargs="*", default=[], metavar="TOPIC",
                    help="wait until these topics have --min-subscribers before starting; stop (exit 3) when "
                         "one falls below that mid-stream")
    ap.add_argument("--min-subscribers", type=int, default=1, help="subscribers each --wait-for topic needs")
    ap.add_argument("--wait-for-readers", nargs="*", default=[], metavar="TOPIC=N",
                    help="also wait until N readers are matched by each TOPIC's sender (this replay for a "
                         "replayed topic, else the matched count its publisher reports on /diagnostics); not "
                         "watched afterwards")
    ap.add_argument("--confirmed-by", nargs="*", default=[], metavar="TOPIC=N",
                    help="also wait until N readers of each replayed TOPIC report on /diagnostics that they "
                         "matched its writer (TOPIC.writers; filter_node does): confirmed from the readers' side")
    ap.add_argument("--wait-timeout-s", default="30", help="for the subscribers, and for their acknowledgements")
    ap.add_argument("--allow-truncated", action="store_true",
                    help="replay what comes before the damage of a damaged or truncated log (recorder killed)")
    ap.add_argument("--gap-limit-s", default=str(GAP_LIMIT_S),
                    help=f"note a log-time gap longer than this, s (default {GAP_LIMIT_S:g})")
    ap.add_argument("--skip-gaps", action="store_true",
                    help="do not wait through log-time gaps longer than --gap-limit-s (the next message goes at once)")
    return ap


def _arguments(argv):
    """(parsed arguments with checked numbers, ROS arguments); ValueError naming a bad value."""
    argv, ros_args = _runner.split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    args.rate = check_number("--rate", args.rate, hint=" (0 = as fast as the subscribers take it)")
    args.start_s = check_number("--start-s", args.start_s)
    args.wait_timeout_s = check_number("--wait-timeout-s", args.wait_timeout_s, lo_open=True)
    args.gap_limit_s = check_number("--gap-limit-s", args.gap_limit_s, lo_open=True)
    if args.min_subscribers < 1:
        raise ValueError(f"--min-subscribers {args.min_subscribers}: must be >= 1")
    args.wait_for_readers = _topic_counts("--wait-for-readers", args.wait_for_readers)
    args.confirmed_by = _topic_counts("--confirmed-by", args.confirmed_by)
    return args, ros_args


def _topic_counts(option: str, items) -> dict[str, int]:
    """{topic: N} of an option's /TOPIC=N items; ValueError naming a bad one."""
    out = {}
    for item in items:
        topic, _, n = item.rpartition("=")
        if not topic.startswith("/") or not n.isdigit() or int(n) < 1:
            raise ValueError(f"{option} {item!r}: allowed /TOPIC=N with N >= 1")
        out[topic] = int(n)
    return out


def _say(kind: str):
    """A function printing ``replay: <kind>: text`` to stderr (notes, progress)."""
    return lambda text: print(f"replay: {kind}: {text}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    try:
        args, ros_args = _arguments(argv)
    except ValueError as e:
        print(f"replay: error: {e}", file=sys.stderr)
        return 2
    use_short_lease()
    _runner.install_signal_handlers()
    rclpy.init(args=["replay"] + ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    stop = _runner.stop_requested.is_set
    try:
        node = Replayer(args.mcap, args.rate, args.topics, not args.no_clock, args.start_s, args.allow_truncated,
                        args.order, lossless_clock=args.rate == 0 or bool(args.wait_for),
                        gap_limit_s=args.gap_limit_s, skip_gaps=args.skip_gaps, note=_say("note"),
                        progress=_say("progress"), clock_hz=args.clock_hz)
        if (args.wait_for or args.wait_for_readers or args.confirmed_by) and not node.wait_for_subscribers(
                args.wait_for, args.wait_timeout_s, args.min_subscribers, stop, args.wait_for_readers,
                args.confirmed_by):
            print(f"replay: fewer than {args.min_subscribers} subscriber(s) on {args.wait_for} (or fewer readers "
                  f"than {args.wait_for_readers}, or fewer confirmed than {args.confirmed_by}) after "
                  f"{args.wait_timeout_s:g} s; replaying anyway",
                  file=sys.stderr)
        n = node.run(stop=stop)
        if node.stopped or stop():
            print(f"replay: stopped by a signal after {n} of {node.total} messages", file=sys.stderr)
            return 130
        node.finish(args.wait_timeout_s)
        print(f"replay: published {n} messages from {args.mcap}: " +
              ", ".join(f"{t} {c}" for t, c in node.sent.items()) + f"; {node.rate_line()}" +
              (f" ({node.retries} publishes waited for a slow reader)" if node.retries else "") +
              (f"; skipped {sum(c for _, c in node.skipped.values())} messages on {len(node.skipped)} topic(s) "
               "of unavailable types" if node.skipped else ""))
        return 0
    except DeliveryError as e:
        print(f"replay: error: {e}", file=sys.stderr)
        return 3
    except (McapFormatError, ValueError, OSError) as e:
        print(f"replay: error: {e}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
