"""MCAP recording and reading in the ROS 2 profile (cdr messages, ros2msg schemas). No ROS imports.

The nodes hand serialized CDR bytes (``rclpy.serialization.serialize_message``) to
:class:`McapRecorder`; schemas are the concatenated .msg definitions found under the ament
prefixes (the layout rosbag2 writes), so ``ros2 bag``, Foxglove and mcap-ros2-support read the
files. Chunks go to disk as they fill (unbuffered file), so a killed recorder loses at most the
last chunk; :meth:`McapRecorder.close` writes the summary and index. A recorder can add metadata
records (:meth:`McapRecorder.add_metadata`, e.g. what it received and missed per topic), read back
with :func:`read_metadata`.

:func:`read_messages` streams one MCAP file or a rosbag2 folder (``metadata.yaml`` + its ``.mcap``
files, in the order the metadata lists them), in log-time order (default) or in the order the
messages appear in the file(s) (``order="file"``: what a logger wrote, out-of-order arrivals kept);
the reading itself (any valid MCAP, damage named with its offset) is :mod:`.mcap_reader`.
"""
from __future__ import annotations

import heapq
import os
import re
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Iterator

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from racecar_sim_ros.logs.mcap_reader import (ChannelInfo, FileReader, McapDamaged, McapFormatError,  # noqa: F401
                                              RecordedMessage)
from racecar_sim_ros.model import outputs
from racecar_sim_ros.model.errors import RacecarError

#: message orders of :func:`read_messages`
ORDERS = ("log", "file")
PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


class RecordingWriteError(RacecarError):
    """The disk refused a write of a recording (full, quota, file size limit): names the file and why."""


def describe_os_error(e: OSError) -> str:
    """``[Errno 28] No space left on device`` without the file name (the caller names the file)."""
    return f"[Errno {e.errno}] {e.strerror}" if e.errno is not None and e.strerror else str(e)


def _prefixes() -> list[Path]:
    out = []
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        out += [Path(p) for p in os.environ.get(var, "").split(os.pathsep) if p]
    out.append(Path(sys.prefix))
    return out


def find_msg_file(type_name: str) -> Path:
    """The .msg file of 'pkg/msg/Type' (or 'pkg/Type') under the ament prefixes."""
    pkg, _, name = _split(type_name)
    for prefix in _prefixes():
        p = prefix / "share" / pkg / "msg" / f"{name}.msg"
        if p.is_file():
            return p
    raise McapFormatError(f"message definition {pkg}/msg/{name}.msg not found under AMENT_PREFIX_PATH")


#: the messages rosidl generates from an .action file: name suffix -> definition ({b}: pkg/Base)
ACTION_PARTS = {
    "Goal": 0, "Result": 1, "Feedback": 2,
    "FeedbackMessage": "unique_identifier_msgs/UUID goal_id\n{b}_Feedback feedback\n",
    "SendGoal_Request": "unique_identifier_msgs/UUID goal_id\n{b}_Goal goal\n",
    "SendGoal_Response": "bool accepted\nbuiltin_interfaces/Time stamp\n",
    "GetResult_Request": "unique_identifier_msgs/UUID goal_id\n",
    "GetResult_Response": "int8 status\n{b}_Result result\n",
    "SendGoal_Event": "service_msgs/ServiceEventInfo info\n{b}_SendGoal_Request[<=1] request\n"
                      "{b}_SendGoal_Response[<=1] response\n",
    "GetResult_Event": "service_msgs/ServiceEventInfo info\n{b}_GetResult_Request[<=1] request\n"
                       "{b}_GetResult_Response[<=1] response\n",
}
#: the messages rosidl generates from a .srv file
SERVICE_PARTS = {"Request": 0, "Response": 1,
                 "Event": "service_msgs/ServiceEventInfo info\n{b}_Request[<=1] request\n{b}_Response[<=1] response\n"}


def _share_file(pkg: str, sub: str, name: str) -> Path | None:
    for prefix in _prefixes():
        p = prefix / "share" / pkg / sub / name
        if p.is_file():
            return p
    return None


def _sections(path: Path) -> list[str]:
    """The parts of an .action / .srv file (between the ``---`` lines)."""
    parts, cur = [], []
    for line in path.read_text().splitlines():
        if line.strip() == "---":
            parts.append("\n".join(cur) + "\n")
            cur = []
        else:
            cur.append(line)
    return parts + ["\n".join(cur) + "\n"]


def definition_text(type_name: str) -> str:
    """The .msg text of a message type: its .msg file, or for the messages rosidl makes from an
    action or a service (``pkg/action/Base_FeedbackMessage``, ``pkg/srv/Base_Event``, ...) the
    part of the .action / .srv file or the fields rosidl gives them."""
    pkg, _, name = _split(type_name)
    found = _share_file(pkg, "msg", f"{name}.msg")
    if found is not None:
        return found.read_text()
    base, _, suffix = name.partition("_")
    for sub, parts in (("action", ACTION_PARTS), ("srv", SERVICE_PARTS)):
        src = _share_file(pkg, sub, f"{base}.{sub}")
        if src is not None and suffix in parts:
            part = parts[suffix]
            return _sections(src)[part] if isinstance(part, int) else part.format(b=f"{pkg}/{base}")
    return find_msg_file(type_name).read_text()  # raises: not found


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    raise McapFormatError(f"message type {type_name!r} is not of the form pkg/msg/Type")


def _dependencies(text: str, pkg: str) -> list[str]:
    """Non-primitive field types of a .msg text, as 'pkg/Type'."""
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        tokens = line.split()
        if len(tokens) < 2 or "=" in tokens[1] or (len(tokens) > 2 and tokens[2].startswith("=")):
            continue  # blank, comment or constant
        t = re.sub(r"\[.*\]$", "", tokens[0])
        t = re.sub(r"<=\d+$", "", t)
        if t in PRIMITIVES:
            continue
        if t == "Header":
            t = "std_msgs/Header"
        if "/" not in t:
            t = f"{pkg}/{t}"
        deps.append(t)
    return deps


def ros2_schema_text(type_name: str) -> str:
    """The ros2msg schema text of a message type with all its dependencies (as rosbag2 writes it)."""
    pkg, _, name = _split(type_name)
    main = definition_text(type_name)
    seen: dict[str, str] = {}
    todo = _dependencies(main, pkg)
    while todo:
        dep = todo.pop(0)
        dp, _, dn = _split(dep)
        key = f"{dp}/{dn}"
        if key in seen:
            continue
        text = definition_text(key)
        seen[key] = text
        todo += _dependencies(text, dp)
    parts = [main.rstrip("\n")]
    for key, text in seen.items():
        parts.append(f"{SEPARATOR}\nMSG: {key}\n{text.rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


class _FlushingFile:
    """An unbuffered file: what the MCAP writer writes (whole records) is on disk at once. A write
    is written whole or not at all: when the disk refuses it (full, quota, file size limit) the
    file is cut back to the end of the previous write, so it ends with complete records, and the
    OSError is raised."""

    def __init__(self, path: Path):
        self._f = open(path, "wb", buffering=0)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        try:
            done = 0
            while done < len(view):
                done += self._f.write(view[done:])  # a short write on a nearly full disk: write the rest
        except OSError:
            self._f.truncate(self._pos)
            self._f.seek(self._pos)
            raise
        self._pos += done
        return done

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._f.close()


class McapRecorder:
    """Thread-safe MCAP writer for serialized ROS 2 messages. Use as a context manager or close().

    The output is checked first (:func:`~racecar_sim_ros.model.outputs.check_output`): a FIFO,
    device or folder, or an existing file that is not an MCAP (a raw log) is refused before
    anything is opened. A write the disk refuses (``OSError``: full, quota, size limit) ends the
    writing: the error is kept in ``error``, the file keeps the complete records written before
    it (no summary: read it as a truncated file), and every later write raises
    :class:`RecordingWriteError` naming the file and the first error."""

    def __init__(self, path: str | Path, chunk_size: int = 256 * 1024, compression: str = "zstd"):
        self.path = outputs.check_output(path, magic=outputs.MCAP_MAGIC)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = _FlushingFile(self.path)
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self._w = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.closed = False
        self.error: OSError | None = None
        with self._writing("the header"):
            self._w.start(profile="ros2", library="racecar_sim_ros")

    @contextmanager
    def _writing(self, what: str):
        """Run a write of the MCAP writer; a refused write becomes :attr:`error` (the first one)
        and a :class:`RecordingWriteError`, and so does any write after it."""
        if self.error is not None:
            raise RecordingWriteError(f"{self.path}: {what} not written: writing stopped at the earlier error "
                                      f"({describe_os_error(self.error)})")
        try:
            yield
        except OSError as e:
            self.error = e
            raise RecordingWriteError(f"{self.path}: writing {what} failed ({describe_os_error(e)}); the file keeps "
                                      "the complete chunks written before, without summary") from None

    def add_topic(self, topic: str, type_name: str, schema_text: str | None = None) -> None:
        """Register a topic with its type ('pkg/msg/Type'); the schema is looked up if not given."""
        with self._lock:
            if topic in self._channels:
                return
            with self._writing(f"the channel of {topic}"):
                if type_name not in self._schemas:
                    text = schema_text if schema_text is not None else ros2_schema_text(type_name)
                    self._schemas[type_name] = self._w.register_schema(type_name, "ros2msg", text.encode())
                self._channels[topic] = self._w.register_channel(topic, "cdr", self._schemas[type_name])
            self._seq[topic] = 0
            self.counts[topic] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int | None = None, publish_time_ns: int | None = None) -> None:
        """Write one serialized message (topic must be registered)."""
        if log_time_ns is None:
            log_time_ns = time.time_ns()
        with self._lock:
            if self.closed:
                raise McapFormatError(f"recording {self.path} is closed; message on {topic} not written")
            ch = self._channels[topic]
            with self._writing(f"a message on {topic}"):
                self._w.add_message(ch, log_time=log_time_ns, data=bytes(data),
                                    publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
                                    sequence=self._seq[topic])
            self._seq[topic] += 1
            self.counts[topic] += 1

    def add_metadata(self, name: str, data: dict) -> None:
        """Write a metadata record (``name``, string keys and values; other values are str()-ed)."""
        with self._lock:
            if self.closed:
                raise McapFormatError(f"recording {self.path} is closed; metadata {name!r} not written")
            with self._writing(f"the metadata {name!r}"):
                self._w.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def close(self) -> None:
        """Write the summary and index; the file is then complete. After a refused write the file
        is only closed (it ends with the complete records written before; no summary).
        Idempotent; raises :class:`RecordingWriteError` when the summary cannot be written."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            try:
                if self.error is None:
                    with self._writing("the summary"):
                        self._w.finish()
            finally:
                self._file.close()

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def check_ros2(channel: ChannelInfo, path: Path) -> None:
    if not channel.ros2:
        raise McapFormatError(f"{path}: topic {channel.topic} is not ROS 2 (schema encoding "
                              f"{channel.schema_encoding or None!r}, message encoding {channel.message_encoding!r}; "
                              "expected ros2msg / cdr)")


def bag_files(path: str | Path) -> list[Path]:
    """The MCAP files of ``path``: the file itself, or the ``.mcap`` files of a rosbag2 folder in
    the order its ``metadata.yaml`` lists them (``relative_file_paths``). Refused with the reason:
    a missing path, a folder without ``metadata.yaml``, a bag of another storage (sqlite3), a listed
    file that is missing."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.exists():
        raise McapFormatError(f"{p}: no such file or folder")
    if not p.is_dir():
        raise McapFormatError(f"{p}: not a file or a folder")
    meta = p / "metadata.yaml"
    if not meta.is_file():
        raise McapFormatError(f"{p}: a folder without metadata.yaml is not a rosbag2 folder "
                              "(give the .mcap file itself)")
    import yaml

    try:
        info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information") or {}
    except (yaml.YAMLError, AttributeError) as e:
        raise McapFormatError(f"{meta}: not a rosbag2 metadata.yaml ({' '.join(str(e).split())})") from None
    storage = info.get("storage_identifier", "mcap")
    if storage != "mcap":
        raise McapFormatError(f"{p}: rosbag2 storage {storage!r}; only 'mcap' is read "
                              "(convert it with `ros2 bag convert`)")
    files = [_bag_member(p, n) for n in _listed(p, info.get("relative_file_paths"))]
    missing = [str(f.name) for f in files if not f.is_file()]
    if missing:
        raise McapFormatError(f"{p}: metadata.yaml lists {', '.join(missing)}, not in the folder")
    if not files:
        raise McapFormatError(f"{p}: rosbag2 folder without .mcap files")
    return files


def _listed(p: Path, names) -> list[str]:
    """The file names of ``relative_file_paths`` (a list, or one name as a string), or the folder's
    .mcap files when it lists none."""
    if isinstance(names, str):
        return [names]
    if not names:
        return sorted(f.name for f in p.glob("*.mcap"))
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise McapFormatError(f"{p / 'metadata.yaml'}: relative_file_paths = {names!r}; expected a list of file names")
    return names


def _bag_member(p: Path, name: str) -> Path:
    """``name`` of metadata.yaml as a path inside the bag folder ``p`` (older rosbag2 wrote it with
    the folder's own name in front); a path leading out of the folder is refused."""
    f = p / name
    parts = Path(name).parts
    if not f.exists() and len(parts) > 1 and parts[0] == p.name:
        f = p.parent / name
    root = p.resolve()
    if Path(name).is_absolute() or root not in f.resolve().parents:
        raise McapFormatError(f"{p / 'metadata.yaml'}: relative_file_paths names {name!r}, outside the bag folder "
                              f"{p}; expected files inside it")
    return f


def open_files(path: str | Path, allow_truncated: bool = False, note=None) -> list[FileReader]:
    """A :class:`~racecar_sim_ros.logs.mcap_reader.FileReader` per file of ``path`` (an MCAP file or
    a rosbag2 folder); ``note(text)`` is told once about a linear scan or a truncated tail."""
    readers = [FileReader(f, allow_truncated, note) for f in bag_files(path)]
    for r in readers:
        if r.profile not in ("ros2", ""):
            raise McapFormatError(f"{r.path}: MCAP profile {r.profile!r} is not 'ros2'")
    return readers


def read_messages(path: str | Path, topics: Iterable[str] | None = None, allow_truncated: bool = False,
                  order: str = "log", note=None, readers: list[FileReader] | None = None) -> Iterator[RecordedMessage]:
    """Messages of a ROS 2 MCAP file or rosbag2 folder (raw CDR), streamed, in log-time order
    (``order="log"``; several files of a folder are merged) or as they appear in the file(s)
    (``order="file"``; the files one after the other).

    A damaged or truncated file raises :class:`McapDamaged` where the damage is met; with
    ``allow_truncated`` the reading stops there instead (``note`` says where). ``readers``: those of
    :func:`open_files` (to read their channels and counts afterwards).
    """
    if order not in ORDERS:
        raise McapFormatError(f"order {order!r}: allowed {' | '.join(ORDERS)}")
    readers = readers if readers is not None else open_files(path, allow_truncated, note)
    wanted = set(topics) if topics is not None else None
    streams = [_checked(r.messages(order, wanted), r.path) for r in readers]
    if len(streams) == 1:
        yield from streams[0]
    elif order == "file":
        for s in streams:
            yield from s
    else:
        yield from heapq.merge(*streams, key=lambda m: m.log_time_ns)


def _checked(messages: Iterator[RecordedMessage], path: Path) -> Iterator[RecordedMessage]:
    ok: set[int] = set()
    for m in messages:
        if id(m.channel) not in ok:
            check_ros2(m.channel, path)
            ok.add(id(m.channel))
        yield m


def read_metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """The metadata records of a complete MCAP file (name -> key/value strings; for a rosbag2
    folder, of its files merged in order)."""
    out: dict[str, dict[str, str]] = {}
    for p in bag_files(path):
        with open(p, "rb") as f:
            try:
                for rec in make_reader(f).iter_metadata():
                    out.setdefault(rec.name, {}).update(rec.metadata)
            except Exception as e:  # a file without summary: read the records in sequence
                raise McapFormatError(f"{p}: metadata not readable ({' '.join(str(e).split())})") from None
    return out


def summarize(path: str | Path, allow_truncated: bool = False, note=None) -> dict[str, dict]:
    """Per topic: type and message count of a ROS 2 MCAP file or rosbag2 folder, after reading it
    once through (:meth:`FileReader.scan`: a damaged file raises :class:`McapDamaged`)."""
    out: dict[str, dict] = {}
    for r in open_files(path, allow_truncated, note):
        r.scan()
        for ch in r.channels.values():
            check_ros2(ch, r.path)
            d = out.setdefault(ch.topic, {"type": ch.type_name, "count": 0})
            d["count"] += ch.count
    return out
