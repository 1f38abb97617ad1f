"""The main job's handoffs, confirmed by counts (docs/handoffs.md): what the replay sent to
filter_node, what filter_node published to each collector of the voltage estimates, and what each
collector says it received.

:class:`HandoffWatch` subscribes the job's own node to the estimates (with their publication
sequence numbers), to filter_node's status (its ``received.<input>`` and ``estimates_published``
counts) and to /diagnostics (the collectors' ``voltage estimates received`` reports); its own
delivery report says the writers its estimate subscription matched (``<topic>.writers``, every
second and within 0.05 s of a match), as the other collectors' do.
:func:`confirm` waits, on events, until filter_node has taken in every message the log holds and
every collector holds every estimate filter_node published, without a hole; otherwise it raises
one line naming the handoff that failed, what was received and what was expected.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray

from racecar_sim_interfaces.msg import VoltageEstimate
from racecar_sim_ros.logs import topics
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.nodes.infra.delivery import DeliveryReport
from racecar_sim_ros.nodes.infra.handoff import SequenceLedger, reported_received
from racecar_sim_ros.nodes.infra.qos import qos_for
from racecar_sim_ros.nodes.infra.recording import take_pending

ESTIMATE_TOPIC = topics.full(topics.VOLTAGE_ESTIMATE.name)
STATUS_TOPIC = topics.full(topics.FILTER_STATUS.name)
#: filter_node's status[0] (nodes.filter_node.STREAM_STATUS)
STREAM_STATUS = "racecar_sim: filter_node voltage stream"
#: the inputs of filter_node the replay feeds: relative name (the status key) -> absolute topic
INPUTS = {t.name: topics.full(t.name) for t in (topics.BATTERY, topics.BATTERY_SAMPLES)}


class HandoffError(RacecarError):
    """A handoff of the main job did not complete: names it, what was received and what was expected."""


class HandoffWatch:
    """The counts the main job confirms its handoffs with (see the module docstring)."""

    def __init__(self, node):
        self.estimates: list = []  # VoltageEstimate messages, as received
        self.ledger = SequenceLedger()
        self.filter_status: dict[str, str] = {}  # the newest status[0] values of filter_node
        self.collectors: dict[str, dict[str, int]] = {}  # node base name -> its newest report
        self._sub = node.create_subscription(VoltageEstimate, ESTIMATE_TOPIC, self._on_estimate,
                                             qos_for(topics.VOLTAGE_ESTIMATE))
        node.create_subscription(DiagnosticArray, STATUS_TOPIC, self._on_status, qos_for(topics.FILTER_STATUS))
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                 qos_for(topics.DIAGNOSTICS))
        self.delivery = DeliveryReport(node)
        self.delivery.listen(ESTIMATE_TOPIC, self._sub)
        self.delivery.publish_on_match()
        node.create_timer(1.0, self.delivery.publish)

    def _on_estimate(self, msg, info) -> None:
        """This estimate and every one queued behind it (one executor turn for a queue), in order."""
        for m, i in [(msg, info), *take_pending(self._sub, with_info=True)]:
            self.estimates.append(m)
            self.ledger.take(i.get("publication_sequence_number") if isinstance(i, dict) else None)

    def _on_status(self, arr) -> None:
        for st in arr.status:
            if st.name == STREAM_STATUS:
                self.filter_status = {kv.key: kv.value for kv in st.values}

    def _on_diagnostics(self, arr) -> None:
        for node, values in reported_received(arr).items():
            self.collectors[node.rsplit("/", 1)[-1]] = values

    def filter_received(self, name: str) -> int:
        """Messages of input ``name`` (relative) filter_node reported taken in (0: no status yet)."""
        return int(self.filter_status.get(f"received.{name}", 0))

    def estimates_published(self) -> int:
        return int(self.filter_status.get("estimates_published", 0))

    def held(self, collector: str) -> dict[str, int]:
        """received / holes / first_seq / last_seq of a collector (``main_job``: this job)."""
        if collector == "main_job":
            return self.ledger.as_dict()
        return self.collectors.get(collector, {})


def _whole(held: dict, n: int) -> bool:
    """Numbers 1..n, each once (received n, no hole, the last n)."""
    return held.get("received") == n and held.get("holes") == 0 and held.get("last_seq") == n


def confirm(job, watch: HandoffWatch, sent: dict[str, int], collectors: tuple[str, ...], timeout_s: float) -> dict:
    """Wait until filter_node has taken in ``sent`` (absolute input topic -> messages in the log),
    then until every collector holds all of filter_node's estimates. Returns the handoffs:
    ``"<from> -> <to> <topic>"`` -> {"sent", "received"}. HandoffError naming the first handoff
    that did not complete within ``timeout_s`` (counted from the last progress on it)."""
    rel = {topic: name for name, topic in INPUTS.items() if topic in sent}

    def fed() -> bool:
        return all(watch.filter_received(rel[t]) >= n for t, n in sent.items())
    _wait(job, fed, timeout_s, lambda: "; ".join(
        f"handoff replay -> filter_node {t}: filter_node took in {watch.filter_received(rel[t])} of the {n} messages "
        "sent" for t, n in sent.items()), progress=lambda: sum(watch.filter_received(rel[t]) for t in sent))
    out = {f"replay -> filter_node {t}": {"sent": n, "received": watch.filter_received(rel[t])} for t, n in sent.items()}
    n_est = watch.estimates_published()
    for who in collectors:
        _wait(job, lambda: _whole(watch.held(who), n_est), timeout_s, lambda: _describe(who, watch.held(who), n_est),
              progress=lambda: watch.held(who).get("received", 0))
        out[f"filter_node -> {who} {ESTIMATE_TOPIC}"] = {"sent": n_est, "received": watch.held(who)["received"]}
    return out


def _describe(who: str, held: dict, n: int) -> str:
    if not held:
        return f"handoff filter_node -> {who} {ESTIMATE_TOPIC}: {who} reported nothing of the {n} estimates sent"
    return (f"handoff filter_node -> {who} {ESTIMATE_TOPIC}: received {held.get('received')} of the {n} estimates "
            f"sent (numbers {held.get('first_seq')}..{held.get('last_seq')}, {held.get('holes', 0)} in holes)")


def _wait(job, done, timeout_s: float, what, progress) -> None:
    """Spin the job until ``done()``; HandoffError ``what()`` when ``progress()`` stood still for
    ``timeout_s`` (a slow but moving handoff is waited for)."""
    last, since = progress(), time.monotonic()
    while not done():
        now = progress()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since > timeout_s:
            raise HandoffError(f"main job: {what()} within {timeout_s:g} s (logs in {job.logs})")
        job.check()
        job.executor.spin_once(timeout_sec=0.05)


def with_recording(handoffs: dict, counts: dict[str, int]) -> dict:
    """``handoffs`` with the recorder's share (``counts``: topic -> messages in the recording) of
    every stream in it: the battery messages the replay sent, the estimates filter_node sent."""
    out = dict(handoffs)
    for key, v in handoffs.items():
        sender, _, rest = key.partition(" -> ")
        topic = rest.rsplit(" ", 1)[-1]
        name = f"{sender} -> recorder {topic}"
        if name not in out:
            out[name] = {"sent": v["sent"], "received": int(counts.get(topic, 0))}
    return out


def line(handoffs: dict) -> str:
    """``Handoffs (received/sent): replay -> filter_node /racecar/battery 13960/13960, ...``."""
    return "Handoffs (received/sent): " + ", ".join(f"{k} {v['received']}/{v['sent']}" for k, v in handoffs.items())
