"""Handoff accounting on the collecting side: which numbered messages of a series arrived, what the
sender says it sent, and the collector's own report of it on /diagnostics (docs/handoffs.md).

:class:`SequenceLedger` keeps a publisher's publication sequence numbers (the RMW numbers each
writer's messages 1, 2, ...) and the sender's count; :meth:`SequenceLedger.missing` is the one line
a collector refuses with. A collector reports what it holds as one DiagnosticStatus named
:func:`received_name` (keys ``received``, ``holes``, ``first_seq``, ``last_seq``,
``sender_published``); :func:`reported_received` reads such reports back (the main job waits on
them before it asks a node to answer from the series). No ROS in the ledger.
"""
from __future__ import annotations

#: the DiagnosticStatus name of a collector's report: RECEIVED_PREFIX + node + RECEIVED_SUFFIX
RECEIVED_PREFIX, RECEIVED_SUFFIX = "racecar_sim: ", " voltage estimates received"


def received_name(node: str) -> str:
    """The name of ``node``'s (fully qualified) collector report."""
    return f"{RECEIVED_PREFIX}{node}{RECEIVED_SUFFIX}"


def reported_received(array) -> dict[str, dict[str, int]]:
    """The collector reports in a DiagnosticArray: node (fully qualified) -> key -> int."""
    out = {}
    for st in array.status:
        if st.name.startswith(RECEIVED_PREFIX) and st.name.endswith(RECEIVED_SUFFIX):
            node = st.name[len(RECEIVED_PREFIX):-len(RECEIVED_SUFFIX)]
            vals = {}
            for kv in st.values:
                try:
                    vals[kv.key] = int(kv.value)
                except ValueError:
                    continue
            out[node] = vals
    return out


class SequenceLedger:
    """What a collector knows of one publisher's numbered series: the publication sequence numbers
    received (1, 2, ... per writer; a number going back is a new writer, counted from there; a new
    series of the same writer, e.g. a new log, starts the count again at its first message) and the
    count the sender reported (its delivery report). No ROS in it."""

    def __init__(self) -> None:
        self.first: int | None = None  # the first number of the present writer
        self.last = 0
        self.received = 0  # messages of the present writer
        self.unnumbered = 0  # messages without a sequence number (the RMW gives none)
        self.sender_published: int | None = None
        self.series_start = False  # ``first`` is where a new series began (nothing before it is missing)

    def take(self, seq: int | None, new_series: bool = False) -> None:
        """One message with publication sequence number ``seq`` (None / 0: the RMW gives none);
        ``new_series``: it starts a new series of the same writer (the earlier ones no longer count)."""
        if not seq:
            self.unnumbered += 1
            return
        if self.first is None or seq <= self.last:  # a new writer (restarted publisher)
            self.first, self.received, self.sender_published, self.series_start = seq, 0, None, False
        elif new_series:
            self.first, self.received, self.series_start = seq, 0, True
        self.last = seq
        self.received += 1

    def sent(self, n: int) -> None:
        """The sender's count (the newest report wins: a restarted sender counts from 0 again)."""
        self.sender_published = int(n)

    @property
    def on_the_way(self) -> bool:
        """Only a tail is missing (no hole, nothing missed at the start): waiting can complete it."""
        return (self.sender_published is not None and self.sender_published > self.last and self.holes == 0
                and not self.missed_start)

    @property
    def missed_start(self) -> int:
        """Messages of the series sent before the first one received (0: none)."""
        return 0 if self.first is None or self.series_start else self.first - 1

    @property
    def holes(self) -> int:
        return 0 if self.first is None else (self.last - self.first + 1) - self.received

    def missing(self, what: str) -> str | None:
        """One line on what did not arrive of ``what``, or None."""
        parts = []
        if self.missed_start:
            parts.append(f"the first {self.missed_start} (sent before this node was matched)")
        if self.holes:
            parts.append(f"{self.holes} in holes between {self.first} and {self.last}")
        pub = self.sender_published
        if pub is not None and pub > self.last:
            parts.append(f"{pub - self.last} after number {self.last} (numbers {self.last + 1}..{pub})")
        if not parts:
            return None
        first = self.last + 1 if self.first is None else self.first  # nothing received yet: from number 1
        total = (pub if pub is not None and pub >= self.last else self.last) - (first - 1 - self.missed_start)
        return f"{what}: received {self.received} of {total} published; missing " + ", ".join(parts)

    def as_dict(self) -> dict:
        return {"received": self.received, "holes": self.holes, "first_seq": self.first or 0, "last_seq": self.last,
                "sender_published": -1 if self.sender_published is None else self.sender_published,
                "unnumbered": self.unnumbered}
