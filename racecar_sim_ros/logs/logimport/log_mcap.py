"""Writing a logger file's samples as a ROS 2 MCAP (topics and messages: see
:mod:`racecar_sim_ros.logs.logimport`): :func:`write_log_mcap`, :func:`import_log`."""
from __future__ import annotations

import heapq
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from racecar_sim_ros.logs import stream_contract, topics
from racecar_sim_ros.logs.logimport.checks import ImportOptions, check_samples
from racecar_sim_ros.logs.logimport.logfile import ROLES, LogImportError, LoggerData, LogMapping
from racecar_sim_ros.logs.mcap_io import McapFormatError, ros2_schema_text
from racecar_sim_ros.logs.stream_contract import (TOPIC_BATTERY, TOPIC_SAMPLES, TOPIC_VELOCITY,  # noqa: F401
                                                   TYPE_BATTERY, TYPE_SAMPLES, TYPE_VELOCITY, Rows, Stream, StreamPlan,
                                                   stamps_ns)
from racecar_sim_ros.measured import RepairReport
from racecar_sim_ros.model import encoding, outputs

TOPIC_INFO = topics.full(topics.LOG_INFO.name)
TYPE_INFO = topics.LOG_INFO.type
METADATA_NAME = "racecar_sim_log_info"
PROGRESS_MESSAGES = 65536  # a progress callback hears of this many messages at a time
MAX_STAMP_S = 2.0 ** 31  # a ROS stamp's int32 seconds end at 2038-01-19T03:14:08 UTC


@dataclass
class ImportSummary:
    """What an import wrote."""

    source: str
    out: str
    fmt: str
    columns: dict
    n_rows: int  # samples in the file
    n_written: int  # voltage samples written
    rate_hz: float
    duration_s: float
    t_first_s: float
    t_last_s: float
    t0_ns: int
    batched: bool
    bad_samples: str
    report: dict  # the validator's RepairReport (as_dict)
    current_nan: int = 0
    speed_nan: int = 0
    speed_block: int = 1
    time_outliers: int = 0  # corrupt time stamps dropped (repair; logs.logimport.checks.time_outliers)
    truncated: dict[str, int] = field(default_factory=dict)  # channel -> samples cut (incomplete TDMS, repair)
    topics: dict[str, dict] = field(default_factory=dict)  # topic -> {type, count}
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        r = self.report
        cols = []
        for role in ROLES:
            c = self.columns.get(role)
            if c is None:
                continue
            nm = c.get("name") or c.get("source", "?")
            s = f"{role} {nm!r} [{c.get('unit', 's')}]"
            if role == "voltage" and c.get("scale", 1.0) != 1.0:
                s += f" x {c['scale']:g}"
            if role == "voltage" and c.get("voltage_offset_v", 0.0) != 0.0:
                s += f" {'+' if c['voltage_offset_v'] >= 0 else '-'} {abs(c['voltage_offset_v']):g} V"
            if role == "current" and c.get("sign", 1.0) < 0:
                s += " (sign flipped)"
            cols.append(s)
        lines = [f"imported {self.source} ({self.fmt}) -> {self.out}",
                 "  mapping: " + ", ".join(cols),
                 f"  samples: {self.n_rows} in the file, {self.n_written} voltage samples written, "
                 f"{self.rate_hz:.6g} Hz, {self.duration_s:.4g} s (t = {self.t_first_s:.6g} .. {self.t_last_s:.6g} s"
                 + (f", start {np.datetime64(self.t0_ns, 'ns')} UTC" if self.t0_ns else "") + ")"]
        bad = [f"{self.time_outliers} time outlier(s)"] if self.time_outliers else []
        for label, key in (("NaN/Inf", "nan_dropped"), ("out of range", "out_of_range_dropped"),
                           ("out of order", "out_of_order_dropped"), ("duplicate time", "duplicate_dropped")):
            if r.get(key):
                bad.append(f"{r[key]} {label}")
        if r.get("gaps"):
            bad.append(f"{len(r['gaps'])} gap(s) > {r['gap_threshold_s']:.3g} s ({r['gap_bridged_s']:.4g} s)")
        verb = {"drop": "dropped (gaps left as gaps)", "keep": "kept as logged, for the filter node to reject",
                "error": ""}[self.bad_samples]
        lines.append("  bad voltage samples: " + (("; ".join(bad) + f": {verb}") if bad else "none"))
        if self.current_nan or self.speed_nan:
            lines.append(f"  NaN cells: current {self.current_nan} (written as NaN), speed {self.speed_nan} (left out)")
        for ch, k in self.truncated.items():
            lines.append(f"  truncated: {k} samples of channel {ch!r} beyond the common length dropped")
        for n in self.notes:
            lines.append(f"  note: {n}")
        lines.append("  topics: " + "; ".join(f"{t} {d['type']} x {d['count']}" for t, d in self.topics.items()))
        return "\n".join(lines)



@dataclass
class CheckedRows:
    """The rows to write (``plan.blocks()``) and what decides the topics, with the figures of the summary."""

    plan: StreamPlan
    n: int  # rows to write
    t_first: float  # s
    t_last: float  # s
    first_stamp: int  # ns
    rate: float  # Hz
    current_nan: int = 0
    speed_nan: int = 0


def _before_1970(data: LoggerData, t0: float) -> str:
    """The one refusal of a series that would start before 1970 (a ROS stamp cannot be negative)."""
    if not data.absolute_time:
        return (f"{data.source}: {data.name('time')} starts at {t0!r} s: a ROS stamp cannot be negative; pass a "
                "start_time (--start-time: the absolute time of t = 0)")
    start = str(np.datetime64(int(data.t0_ns + round(t0 * 1e9)), "ns").astype("datetime64[us]"))
    if data.columns.get("time", {}).get("unit") == "datetime":
        return f"{data.source}: {data.name('time')} starts at {start}, before 1970: a ROS stamp cannot be negative"
    return (f"{data.source}: the file's start time is {start}, before 1970: a ROS stamp cannot be negative; pass a "
            "start_time (--start-time: the absolute time of t = 0) to replace it")


def stream_plan(data: LoggerData, period: float, o: ImportOptions, blocks) -> tuple[StreamPlan, float]:
    """The :class:`StreamPlan` of rows of ``data`` with the median step ``period`` [s], and the rate [Hz]."""
    rate = 1.0 / period if period > 0 else math.nan
    block = 1
    if data.v is not None and o.speed_rate_hz is not None and math.isfinite(rate):
        block = max(1, int(round(rate / o.speed_rate_hz)))
    chan = (data.columns.get("voltage") or {}).get("name") or "voltage"
    return StreamPlan(blocks, period, bool(rate > o.high_rate_hz), block, chan, o.frame_id, data.i is not None,
                      data.v is not None, o.batch_s), rate


def _samples(data: LoggerData, mask: np.ndarray, o: ImportOptions) -> CheckedRows:
    every = bool(mask.all())  # then the arrays as read (no copies of a long log)
    t, u = (data.t, data.u) if every else (data.t[mask], data.u[mask])
    i = data.i if data.i is None or every else data.i[mask]
    v = data.v if data.v is None or every else data.v[mask]
    if t[0] + data.t0_ns * 1e-9 < 0:
        raise LogImportError(_before_1970(data, float(t[0])))
    late = np.flatnonzero(t + data.t0_ns * 1e-9 >= MAX_STAMP_S)
    if late.size:
        raise LogImportError(late_stamp(data, int(np.flatnonzero(mask)[late[0]]), late.size))
    fin = np.isfinite(t)
    period = float(np.median(np.diff(t[fin]))) if t.size > 1 else math.nan

    def blocks(size: int = 65536):
        for a in range(0, t.size, size):
            b = a + size
            yield Rows(t[a:b], u[a:b], None if i is None else i[a:b], None if v is None else v[a:b],
                       stamps_ns(t[a:b], data.t0_ns))

    plan, rate = stream_plan(data, period, o, blocks)
    return CheckedRows(plan, int(t.size), float(t[0]), float(t[-1]), int(stamps_ns(t[:1], data.t0_ns)[0]), rate,
                    int((~np.isfinite(i)).sum()) if i is not None else 0,
                    int((~np.isfinite(v)).sum()) if v is not None else 0)


def late_stamp(data: LoggerData, k: int, count: int) -> str:
    """The refusal of row ``k`` (and ``count`` rows in all) beyond 2038 (a ROS stamp's int32 seconds)."""
    return (f"{data.source} {data.where(k)}: {data.name('time')} = {float(data.t[k])!r} s"
            + (f" after the start {np.datetime64(data.t0_ns, 'ns')}" if data.t0_ns else "")
            + " is beyond what a ROS stamp holds (int32 seconds: up to 2038-01-19T03:14:07 UTC); "
            f"expected a time in s before it ({count} such sample(s))")


def _streams(s: CheckedRows) -> tuple[list[Stream], dict[str, str]]:
    """The message streams and topic -> type, the info topic last."""
    streams, types = stream_contract.streams(s.plan)
    types[TOPIC_INFO] = TYPE_INFO
    return streams, types


def _info_message(data: LoggerData, s: CheckedRows, o: ImportOptions, summary: ImportSummary, types: dict[str, str],
                  info: dict | None) -> dict:
    report = summary.report
    return {"synthetic": False, **(info or {}), "source": Path(data.source).name, "format": data.fmt,
            "columns": data.columns, "bad_samples": o.bad_samples,
            "voltage_validation": {k: report[k] for k in ("n_in", "nan_dropped", "out_of_range_dropped",
                                                          "out_of_order_dropped", "duplicate_dropped", "gaps",
                                                          "gap_threshold_s")}
            | {"time_outliers": summary.time_outliers},
            "truncated": summary.truncated,
            "u_range_v": [o.u_min_v, o.u_max_v], "rate_hz": s.rate, "batched": s.plan.batched,
            "speed_block": s.plan.speed_block, "topics": types}


def _schemas(types: dict[str, str]) -> dict[str, str]:
    try:
        return {typ: ros2_schema_text(typ) for typ in dict.fromkeys(types.values())}
    except McapFormatError as e:
        raise LogImportError(f"{e}; source the ROS environment (scripts/env.sh) so that the message definitions "
                             "are found") from None


def _write(out: Path, streams: list[Stream], types: dict[str, str], info_msg: dict, t0_ns: int,
           chunk_size: int, progress=None) -> dict[str, int]:
    """Write the MCAP (to ``out``.part, then renamed): the info message first, then the streams
    merged in time order, then the metadata record. Returns topic -> message count. A failed
    write removes the ``.part`` file and leaves a previous ``out`` as it was. ``progress(n)``:
    n more messages written (every PROGRESS_MESSAGES and at the end)."""
    schemas = _schemas(types)
    counts = {tp: 0 for tp in types}
    tmp = out_part(out)
    done = False
    try:
        with open(tmp, "wb") as fh:
            w = _Ros2Writer(fh, chunk_size, schemas, types)
            text = encoding.dumps(info_msg, sort_keys=True)
            w.write(TOPIC_INFO, {"data": text}, t0_ns, 0)
            counts[TOPIC_INFO] = 1
            n = 0
            for ns, _, tp, msg in heapq.merge(*streams, key=lambda x: (x[0], x[1])):
                w.write(tp, msg, ns, counts[tp])
                counts[tp] += 1
                n += 1
                if progress is not None and n == PROGRESS_MESSAGES:
                    progress(n)
                    n = 0
            if progress is not None:
                progress(n + 1)  # and the info message
            w.add_metadata(METADATA_NAME, {"json": text, "synthetic": str(bool(info_msg.get("synthetic"))).lower(),
                                           "source": info_msg["source"]})
            w.finish()
        tmp.replace(out)
        done = True
    except OSError as e:
        prev = f"the previous {out} is unchanged" if out.exists() else f"{out} was not created"
        raise LogImportError(f"{out}: writing the MCAP failed ({e.strerror or e}); the partial {tmp.name} was "
                             f"removed and {prev}") from None
    finally:
        if not done:
            try:
                tmp.unlink(missing_ok=True)
            except OSError:  # pragma: no cover (the folder went away or became read-only meanwhile)
                pass
    return counts


def check_out(out: str | Path, source: str | Path) -> Path:
    """``out`` as a Path, refused when it is the logger file ``source`` or an existing file that is
    not an MCAP (a raw log); a folder is left to :func:`out_part`, which names the option."""
    out = Path(out)
    return out if out.is_dir() else outputs.check_output(out, [source], magic=outputs.MCAP_MAGIC)
class _Ros2Writer:
    """An MCAP writer in the ROS 2 profile: a channel per topic; a message is a dict (CDR-encoded by
    mcap_ros2's encoder of its schema) or bytes already in CDR."""

    def __init__(self, fh, chunk_size: int, schemas: dict[str, str], types: dict[str, str]):
        import mcap_ros2
        from mcap.writer import LIBRARY_IDENTIFIER, Writer
        from mcap_ros2._dynamic import serialize_dynamic

        self.w = Writer(fh, chunk_size=chunk_size)
        # the header mcap_ros2's own Writer writes (the sample log regenerates byte for byte)
        self.w.start(profile="ros2", library=f"{LIBRARY_IDENTIFIER} mcap-ros2-support/{mcap_ros2.__version__}")
        self.ids = {typ: self.w.register_schema(typ, "ros2msg", txt.encode()) for typ, txt in schemas.items()}
        self.encoders = {typ: serialize_dynamic(typ, txt)[typ] for typ, txt in schemas.items()}
        self.types = types
        self.channels: dict[str, tuple] = {}  # registered at a topic's first message (as mcap_ros2's Writer does)

    def write(self, topic: str, msg, ns: int, sequence: int) -> None:
        ch_enc = self.channels.get(topic)
        if ch_enc is None:
            typ = self.types[topic]
            ch_enc = self.channels[topic] = (self.w.register_channel(topic, "cdr", self.ids[typ]), self.encoders[typ])
        ch, enc = ch_enc
        self.w.add_message(ch, log_time=ns, data=msg if isinstance(msg, bytes) else enc(msg), publish_time=ns,
                           sequence=sequence)

    def add_metadata(self, name: str, data: dict) -> None:
        self.w.add_metadata(name, data)

    def finish(self) -> None:
        self.w.finish()


def out_part(out: Path) -> Path:
    """``out``.part, after checking that ``out``'s folder can be made and written and ``out`` is no folder."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        blocker = next((a for a in (out.parent, *out.parent.parents) if a.exists()), None)
        why = (f"{blocker} is a file, not a folder" if blocker is not None and not blocker.is_dir()
               else e.strerror or str(e))
        raise LogImportError(f"--out {out}: cannot make the output folder {out.parent} ({why}); expected a "
                             "writable folder") from None
    if out.is_dir():
        raise LogImportError(f"--out {out}: is a folder; expected the path of the .mcap file to write")
    return out.with_name(out.name + ".part")


def write_log_mcap(data: LoggerData, out: str | Path, options: ImportOptions | None = None,
                   info: dict | None = None, progress=None) -> ImportSummary:
    """Validate ``data`` (per ``options.bad_samples``) and write the MCAP ``out``; returns the summary.
    ``progress(n)``: n more messages written."""
    o = options or ImportOptions()
    mask, rep, n_outliers = check_samples(data, o)
    return write_samples(data, int(data.t.size), _samples(data, mask, o), rep, n_outliers, out, o, info, progress)


def write_samples(data: LoggerData, n_rows: int, s: CheckedRows, rep: RepairReport, n_outliers: int, out: str | Path,
                  o: ImportOptions, info: dict | None, progress=None) -> ImportSummary:
    """Write the checked rows ``s`` of ``data`` (``n_rows`` in the file) as the MCAP ``out``; the summary."""
    streams, types = _streams(s)
    out = check_out(out, data.source)
    summary = _summary(data, n_rows, s, o, rep, out)
    summary.time_outliers = n_outliers
    counts = _write(out, streams, types, _info_message(data, s, o, summary, types, info), s.first_stamp,
                    o.chunk_size, progress)
    summary.topics = {tp: {"type": types[tp], "count": counts[tp]} for tp in types}
    return summary


def _summary(data: LoggerData, n_rows: int, s: CheckedRows, o: ImportOptions, rep: RepairReport,
             out: Path) -> ImportSummary:
    return ImportSummary(source=data.source, out=str(out), fmt=data.fmt, columns=data.columns,
                         n_rows=n_rows, n_written=s.n, rate_hz=s.rate,
                         duration_s=s.t_last - s.t_first, t_first_s=s.t_first, t_last_s=s.t_last,
                         t0_ns=int(data.t0_ns), batched=s.plan.batched, bad_samples=o.bad_samples,
                         report=rep.as_dict(), current_nan=s.current_nan, speed_nan=s.speed_nan,
                         speed_block=s.plan.speed_block, truncated=dict(data.truncated), notes=list(data.notes))
