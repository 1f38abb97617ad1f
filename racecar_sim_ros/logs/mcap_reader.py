"""Streaming reading of ROS 2 MCAP files: memory bounded by a chunk (plus, in log-time order, the
chunks whose time ranges overlap), never by the file's length. No ROS imports.

Every valid MCAP is read: with a summary and chunk index the chunks are read by the index (log-time
order merges the chunks whose times overlap); without one (the writer left the summary or the index
out, or the recorder was killed) the file is scanned from the start, which a note says once. Schemas
and channels are held once, in :class:`ChannelInfo`; a :class:`RecordedMessage` refers to its
channel. A damaged file (a chunk that does not decompress, a size or CRC that does not match, a
record running past the end, a schema that is not UTF-8) is a :class:`McapDamaged` naming the file,
the record or topic and its byte offset; with ``allow_truncated`` the reading stops there instead,
after what came before (one note says where).
"""
from __future__ import annotations

import heapq
import os
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Callable, Iterator

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Schema

from racecar_sim_ros.model.errors import RacecarError

MAGIC = b"\x89MCAP0\r\n"
#: a chunk's declared uncompressed size above this is damage, not data [bytes]
MAX_CHUNK_BYTES = 1 << 31
#: in log-time order, a file scanned without an index is sorted within this many messages
REORDER_WINDOW = 50_000
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_REC_HEAD = struct.Struct("<BQ")  # opcode, length


class McapFormatError(RacecarError):
    """An MCAP file cannot be used (missing, truncated, not ROS 2, unknown schema...)."""


class McapDamaged(McapFormatError):
    """A damaged MCAP: the message names the file, the record or topic and the byte offset."""

    def __init__(self, path: Path, offset: int, what: str, before: int | None):
        self.path, self.offset, self.what, self.before = path, offset, what, before
        head = "incomplete MCAP" if "truncated" in what else "damaged MCAP"
        readable = "what comes before it is" if before is None else f"the {before} message(s) before it are"
        super().__init__(f"{path}: {head} at byte {offset}: {what}; {readable} read with --allow-truncated")


@dataclass(eq=False)
class ChannelInfo:
    """A channel of an MCAP file with its schema, held once per file."""

    id: int
    topic: str
    type_name: str
    schema_encoding: str
    message_encoding: str
    schema_text: str = field(repr=False, default="")
    count: int = 0  # messages seen (or, from a summary, recorded) on it

    @property
    def ros2(self) -> bool:
        return self.schema_encoding == "ros2msg" and self.message_encoding == "cdr"


class RecordedMessage:
    """One message (raw CDR) and the channel it was recorded on."""

    __slots__ = ("channel", "log_time_ns", "publish_time_ns", "data")

    def __init__(self, channel: ChannelInfo, log_time_ns: int, publish_time_ns: int, data: bytes):
        self.channel, self.log_time_ns, self.publish_time_ns, self.data = channel, log_time_ns, publish_time_ns, data

    @property
    def topic(self) -> str:
        return self.channel.topic

    @property
    def type_name(self) -> str:
        return self.channel.type_name

    @property
    def schema_text(self) -> str:
        return self.channel.schema_text

    def __repr__(self) -> str:
        return f"RecordedMessage({self.topic!r}, {self.type_name!r}, {self.log_time_ns}, {len(self.data)} bytes)"


class FileReader:
    """One MCAP file, read as a stream. :meth:`messages` yields its messages; ``channels`` (id ->
    :class:`ChannelInfo`) fills as they are met (at once from a summary); ``notes`` collects what a
    user should be told once (a linear scan, a truncated tail that was skipped)."""

    def __init__(self, path: Path, allow_truncated: bool = False, note: Callable[[str], None] | None = None):
        self.path, self.allow_truncated = Path(path), allow_truncated
        self._note = note
        self.channels: dict[int, ChannelInfo] = {}
        self._schemas: dict[int, Schema] = {}
        self.size = os.path.getsize(self.path)
        self.indexed = False
        self.read_count = 0  # messages yielded so far
        self._seen = 0  # messages met in the file so far (those before a damage)
        self.damage: McapDamaged | None = None  # set where the reading stopped early (allow_truncated)
        self.message_count: int | None = None  # from the summary's statistics
        self.first_ns: int | None = None  # first and last log time (summary, or once scanned)
        self.last_ns: int | None = None
        self._chunk_indexes: list = []
        self.profile = ""
        with open(self.path, "rb") as f:
            head = f.read(8)
            if head != MAGIC:
                raise McapFormatError(f"{self.path}: not an MCAP file (bad magic {head!r})")
            self._read_summary(f)

    def note(self, text: str) -> None:
        if self._note is not None:
            self._note(text)

    def _read_summary(self, f) -> None:
        from mcap.reader import make_reader

        try:
            f.seek(0)
            reader = make_reader(f)
            summary = reader.get_summary()
            self.profile = reader.get_header().profile
        except Exception:  # McapError, struct/EOF errors of a truncated or damaged footer: scan instead
            summary = None
        if summary is None:
            self.note(f"{self.path}: no summary section; reading it linearly from the start")
            return
        for sid, s in summary.schemas.items():
            self._schemas[sid] = s
        for cid, c in summary.channels.items():
            self._add_channel(c, -1)
        if summary.statistics is not None:
            self.message_count = summary.statistics.message_count
            for cid, n in summary.statistics.channel_message_counts.items():
                if cid in self.channels:
                    self.channels[cid].count = n
        self._chunk_indexes = list(summary.chunk_indexes)
        if summary.statistics is not None and self.message_count:
            self.first_ns, self.last_ns = summary.statistics.message_start_time, summary.statistics.message_end_time
        elif self._chunk_indexes:
            self.first_ns = min(c.message_start_time for c in self._chunk_indexes)
            self.last_ns = max(c.message_end_time for c in self._chunk_indexes)
        # by the index only when the summary has the channels too (else they are in the data section)
        self.indexed = bool(summary.channels) and (bool(self._chunk_indexes) or self.message_count == 0)
        if not self.indexed:
            self.message_count = None  # counted while scanning
            self.note(f"{self.path}: no chunk index (or no channels) in the summary; reading it linearly from "
                      "the start")

    def _add_channel(self, c: Channel, offset: int) -> ChannelInfo:
        s = self._schemas.get(c.schema_id)
        if s is None:
            info = ChannelInfo(c.id, c.topic, "", "", c.message_encoding)
        else:
            try:
                text = s.data.decode()
            except UnicodeDecodeError as e:
                raise self._damaged(offset, f"schema {s.name!r} of topic {c.topic} is not UTF-8 ({e.reason} at "
                                    f"byte {e.start} of the schema)") from None
            info = ChannelInfo(c.id, c.topic, s.name, s.encoding, c.message_encoding, text)
        self.channels.setdefault(c.id, info)
        return self.channels[c.id]

    def _damaged(self, offset: int, what: str) -> McapDamaged:
        return McapDamaged(self.path, offset, what, self._seen)

    def messages(self, order: str = "log", wanted: set[str] | None = None) -> Iterator[RecordedMessage]:
        """The messages (on ``wanted`` topics, or all), in log-time or file order."""
        self.read_count = self._seen = 0
        if self.message_count is None:  # counted while reading
            for ch in self.channels.values():
                ch.count = 0
        with open(self.path, "rb") as f:
            if self.indexed:
                src = self._indexed(f, order == "log")
            else:
                src = self._linear(f)
                if order == "log":
                    src = self._window_sorted(src)
            try:
                for m in src:
                    if wanted is None or m.channel.topic in wanted:
                        self.read_count += 1
                        yield m
            except McapDamaged as d:
                if not self.allow_truncated:
                    raise
                self.damage = d
                self.note(f"{self.path}: stopped at byte {d.offset} ({d.what}); {self.read_count} message(s) "
                          "before it read (--allow-truncated)")

    def _window_sorted(self, src: Iterator[RecordedMessage]) -> Iterator[RecordedMessage]:
        heap: list = []
        k = 0
        last = None
        try:
            for m in src:
                heapq.heappush(heap, (m.log_time_ns, k, m))
                k += 1
                if len(heap) > REORDER_WINDOW:
                    t, _, out = heapq.heappop(heap)
                    last = t
                    yield out
                if last is not None and m.log_time_ns < last:
                    raise McapFormatError(f"{self.path}: a message on {m.channel.topic} is out of log-time order by "
                                          f"more than {REORDER_WINDOW} messages in a file without a chunk index; read "
                                          "it in file order (replay --order file)")
        except McapDamaged:
            yield from self._flush(heap)
            raise
        yield from self._flush(heap)

    def _flush(self, heap: list) -> Iterator[RecordedMessage]:
        """What a log-time merge holds, in order (at the end, or before a damage)."""
        while heap:
            yield heapq.heappop(heap)[2]

    def _indexed(self, f, log_order: bool) -> Iterator[RecordedMessage]:
        """By the chunk index: chunk after chunk (file order), or merged by log time, loading a chunk
        only when its first log time is due."""
        chunks = sorted(self._chunk_indexes, key=(lambda c: (c.message_start_time, c.chunk_start_offset))
                        if log_order else (lambda c: c.chunk_start_offset))
        if not log_order:
            for ci in chunks:
                yield from self._chunk_at(f, ci.chunk_start_offset)
            return
        heap: list = []
        k = seq = 0
        try:
            while k < len(chunks) or heap:
                while k < len(chunks) and (not heap or chunks[k].message_start_time <= heap[0][0]):
                    for m in self._chunk_at(f, chunks[k].chunk_start_offset):
                        heapq.heappush(heap, (m.log_time_ns, seq, m))
                        seq += 1
                    k += 1
                if heap:
                    yield heapq.heappop(heap)[2]
        except McapDamaged:
            yield from self._flush(heap)
            raise

    def _chunk_at(self, f, offset: int) -> list[RecordedMessage]:
        return list(self._chunk_records(self._chunk_body(f, offset), offset))

    def _chunk_body(self, f, offset: int) -> bytes:
        f.seek(offset)
        op, length = self._head(f, offset)
        if op != Opcode.CHUNK:
            raise self._damaged(offset, f"the chunk index points at a record of opcode 0x{op:02x}, not a chunk")
        return self._body(f, offset, length)

    def _head(self, f, offset: int) -> tuple[int, int]:
        raw = f.read(9)
        if len(raw) < 9:
            raise self._damaged(offset, "the file ends inside a record header (truncated)")
        op, length = _REC_HEAD.unpack(raw)
        if offset + 9 + length > self.size:
            raise self._damaged(offset, f"record of opcode 0x{op:02x} declares {length} bytes, past the end of "
                                f"the file ({self.size} bytes; truncated)")
        return op, length

    @staticmethod
    def _body(f, offset: int, length: int) -> bytes:
        return f.read(length)

    def _linear(self, f) -> Iterator[RecordedMessage]:
        """Every record from the start; chunks decompressed one at a time."""
        f.seek(8)
        offset = 8
        while True:
            if offset >= self.size:
                raise self._damaged(offset, "the file ends without a footer (truncated: was the recorder killed?)")
            op, length = self._head(f, offset)
            body = self._body(f, offset, length)
            if op == Opcode.CHUNK:
                yield from self._chunk_records(body, offset)
            elif op == Opcode.MESSAGE:
                m = self._message(body, offset)
                if m is not None:
                    yield m
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._definition(op, body, offset)
            elif op == Opcode.FOOTER:
                return
            elif op == Opcode.DATA_END:
                return  # the summary section follows: no messages after it
            offset += 9 + length

    def _definition(self, op: int, body: bytes, offset: int) -> None:
        try:
            if op == Opcode.SCHEMA:
                s = Schema.read(ReadDataStream(BytesIO(body)))
                self._schemas.setdefault(s.id, s)
            else:
                self._add_channel(Channel.read(ReadDataStream(BytesIO(body))), offset)
        except McapDamaged:
            raise
        except Exception as e:  # struct / EOF errors inside the record
            kind = "schema" if op == Opcode.SCHEMA else "channel"
            raise self._damaged(offset, f"{kind} record does not parse ({type(e).__name__})") from None

    def _message(self, body: bytes, offset: int) -> RecordedMessage | None:
        if len(body) < _MSG_HEAD.size:
            raise self._damaged(offset, f"message record of {len(body)} bytes, shorter than its header")
        cid, _, log_t, pub_t = _MSG_HEAD.unpack_from(body)
        ch = self.channels.get(cid)
        if ch is None:
            raise self._damaged(offset, f"message of channel id {cid}, which no channel record defines before it")
        if self.message_count is None:
            ch.count += 1
        self._seen += 1
        return RecordedMessage(ch, log_t, pub_t, body[_MSG_HEAD.size:])

    def _chunk_records(self, body: bytes, offset: int) -> Iterator[RecordedMessage]:
        yield from self._chunk_records_of(self._decompress(body, offset)[0], offset)

    def _chunk_records_of(self, data: bytes, offset: int) -> Iterator[RecordedMessage]:
        pos, end = 0, len(data)
        unpack_head, unpack_msg, hs, ms = _REC_HEAD.unpack_from, _MSG_HEAD.unpack_from, _REC_HEAD.size, _MSG_HEAD.size
        channels, counting = self.channels, self.message_count is None
        while pos < end:
            if pos + hs > end:
                raise self._damaged(offset, f"chunk: a record header at byte {pos} of {end} runs past the chunk's end")
            op, length = unpack_head(data, pos)
            a, b = pos + hs, pos + hs + length
            if b > end:
                raise self._damaged(offset, f"chunk: a record of {length} bytes at byte {pos} runs past the chunk's "
                                    f"end ({end} bytes)")
            if op == Opcode.MESSAGE:
                if length < ms:
                    raise self._damaged(offset, f"chunk: message record of {length} bytes at byte {pos}")
                cid, _, log_t, pub_t = unpack_msg(data, a)
                ch = channels.get(cid)
                if ch is None:
                    raise self._damaged(offset, f"chunk: message of channel id {cid}, which no channel record "
                                        "defines before it")
                if counting:
                    ch.count += 1
                self._seen += 1
                yield RecordedMessage(ch, log_t, pub_t, data[a + ms:b])
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._definition(op, data[a:b], offset)
            pos = b

    def _decompress(self, body: bytes, offset: int) -> tuple[bytes, int]:
        try:
            chunk = Chunk.read(ReadDataStream(BytesIO(body)))
        except Exception as e:
            raise self._damaged(offset, f"chunk record does not parse ({type(e).__name__})") from None
        if chunk.uncompressed_size > MAX_CHUNK_BYTES:
            raise self._damaged(offset, f"chunk declares an uncompressed size of {chunk.uncompressed_size} bytes "
                                f"(more than {MAX_CHUNK_BYTES}: a damaged size field)")
        try:
            if chunk.compression == "zstd":
                import zstandard

                data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
            elif chunk.compression == "lz4":
                import lz4.frame

                data = lz4.frame.decompress(chunk.data)
            elif chunk.compression == "":
                data = chunk.data
            else:
                raise McapFormatError(f"{self.path}: chunk at byte {offset} uses compression "
                                      f"{chunk.compression!r}; allowed zstd, lz4 or none")
        except McapFormatError:
            raise
        except Exception as e:  # zstd / lz4 errors of a corrupted chunk
            raise self._damaged(offset, f"{chunk.compression} chunk does not decompress "
                                f"({' '.join(str(e).split())})") from None
        if len(data) != chunk.uncompressed_size:
            raise self._damaged(offset, f"chunk decompresses to {len(data)} bytes, its header says "
                                f"{chunk.uncompressed_size}")
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise self._damaged(offset, "chunk CRC does not match its data")
        return data, chunk.uncompressed_crc

    def scan(self) -> None:
        """Read the whole file once, keeping nothing: damage raises (or, with ``allow_truncated``,
        sets ``damage``). Indexed: every chunk is decompressed and its size and CRC checked (its
        records walked where it has no CRC, or the summary no statistics to count from)."""
        if not self.indexed:
            lo = hi = None
            for m in self.messages(order="file"):
                t = m.log_time_ns
                if lo is None or t < lo:
                    lo = t
                if hi is None or t > hi:
                    hi = t
            self.first_ns, self.last_ns = lo, hi
            return
        counting = self.message_count is None  # no statistics: count the messages of each chunk
        if counting:
            for ch in self.channels.values():
                ch.count = 0
        with open(self.path, "rb") as f:
            for ci in sorted(self._chunk_indexes, key=lambda c: c.chunk_start_offset):
                try:
                    data, crc = self._decompress(self._chunk_body(f, ci.chunk_start_offset), ci.chunk_start_offset)
                    if not crc or counting:
                        for _ in self._chunk_records_of(data, ci.chunk_start_offset):
                            pass
                except McapDamaged as d:
                    if not self.allow_truncated:
                        raise McapDamaged(self.path, d.offset, d.what, None) from None
                    self.damage = d
                    return
