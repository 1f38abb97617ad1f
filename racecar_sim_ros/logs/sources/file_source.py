"""File source (no ROS): follow a CSV or TDMS file that a logger is still writing, with the same
column/channel and unit mapping as ``racecar_sim import-log`` (:class:`~racecar_sim_ros.logs.
logimport.LogMapping`), and hand over its rows as they appear.

* CSV: complete lines only (a line still being written waits for its newline); the header, the
  delimiter, the column names and their units are found exactly as import-log finds them; a row
  that cannot be parsed (too few cells, a time or voltage that is no number) is counted
  ``malformed`` and skipped; an empty or ``nan`` voltage is handed over as NaN (the filter node
  rejects and counts it, as it does for a replayed log).
* TDMS: the file is read again (npTDMS, readable part) whenever it grew; samples past those
  handed over are new. A segment still being written is read once it is complete.

Time stamps are the file's own: an absolute time column (date-times, TDMS ``wf_start_time``) as
it is, a relative one as ``start_time + t`` (``start_time`` = 0 when not given).

Rotation (the file renamed and a new one created at the path) and truncation are survived: the
source keeps the file it follows open, reads it to its end once a new file is at the path, then
follows the new file from its start (a new header). A file smaller than what was read is taken as
truncated and read again from its start. Rows are counted per file; ``rotations`` and
``truncations`` count the changes.
"""
from __future__ import annotations

import csv
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from racecar_sim_ros.logs.logimport.csv_reader import column_unit, csv_delimiter, csv_header
from racecar_sim_ros.logs.logimport.logfile import LogImportError, LogMapping, resolve_names, unit_factor
from racecar_sim_ros.logs.logimport.reader import detect_format, parse_start_time
from racecar_sim_ros.logs.logimport.tdms_reader import read_tdms
from racecar_sim_ros.logs.sources.base import Block, Source, SourceError, check, finite

FOLLOWED = ("csv", "tdms")
HOLD_S = 1.0  # [s] the first rows wait at most this long for enough rows to tell the sample rate


@dataclass
class FileConfig:
    """The file and its mapping (parameter names of the bridge: ``file.<field>``)."""

    path: str = ""
    format: str = ""  # '' = from the extension
    mapping: LogMapping = field(default_factory=LogMapping)
    start_time: str = ""  # epoch s or ISO 8601 (UTC) of t = 0 of a relative time column; '' = 0
    poll_period_s: float = 0.05  # [s] how often the file is checked for new rows

    def __post_init__(self) -> None:
        check("file.path", self.path, bool(str(self.path).strip()), "must name the logger file to follow")
        try:
            self.format = detect_format(self.path, self.format or None)
        except LogImportError as e:
            raise SourceError(f"parameter file.path / file.format: {e}") from None
        check("file.format", self.format, self.format in FOLLOWED,
              f"the file source follows {' or '.join(FOLLOWED)} files (import an MDF file with import-log)")
        finite("file.poll_period_s", self.poll_period_s, 0.0, 10.0, lo_open=True)
        self.t0_ns = 0
        if str(self.start_time).strip():
            try:
                self.t0_ns = parse_start_time(str(self.start_time).strip())
            except LogImportError as e:
                raise SourceError(f"parameter file.start_time: {e}") from None


class _Rows:
    """New rows of one poll: time stamps [ns], voltage [V], current [A] (NaN where not logged)."""

    def __init__(self):
        self.t: list[int] = []
        self.u: list[float] = []
        self.i: list[float] = []
        self.has_current = False  # the file has a current column / channel

    def extend(self, t, u, i, has_current: bool) -> None:
        self.has_current |= has_current
        self.t.extend(int(x) for x in t)
        self.u.extend(float(x) for x in u)
        self.i.extend(float(x) for x in i)


class _CsvFollower:
    """The rows of one CSV file (one inode), parsed line by line as they are completed."""

    def __init__(self, fh, path: Path, cfg: FileConfig, counts):
        self.fh, self.path, self.cfg, self.counts = fh, path, cfg, counts
        self.m = cfg.mapping
        self.consumed = 0  # bytes read
        self.pending = b""
        self.line_no = 0
        self.spec = None  # (delimiter, {role: (index, unit, factor)}, need) once the header is known
        self.broken: str | None = None

    def rows(self, out: _Rows) -> None:
        data = self.fh.read()
        if not data or self.broken:
            return
        self.consumed += len(data)
        lines = (self.pending + data).split(b"\n")
        self.pending = lines.pop()  # an incomplete last line waits for its newline
        for raw in lines:
            self.line_no += 1
            text = _decode(raw, self.line_no == 1)
            if not text.strip() or text.lstrip().startswith("#"):
                continue
            if self.spec is None:
                if self._first_line(text, out):
                    continue
            self._row(text, out)

    def _first_line(self, text: str, out: _Rows) -> bool:
        """Parse the header (True) or, for a headerless file, the layout of the first row (False)."""
        delim = csv_delimiter(text, self.m)
        first = next(csv.reader([text], delimiter=delim, skipinitialspace=True))
        header, names = csv_header(first, self.m.decimal)
        try:
            idx = resolve_names(names, self.m, "column", f"{self.path}", positional=not header)
            spec = {}
            for role in ("time", "voltage", "current"):
                if role in idx:
                    unit = column_unit(self.path, self.m, role, names[idx[role]], header)
                    spec[role] = (idx[role], unit, None if unit == "datetime" else unit_factor(role, unit))
        except LogImportError as e:
            self.broken = str(e)
            raise SourceError(f"file {self.path}: {e}") from None
        self.spec = (delim, spec, max(k for k, _, _ in spec.values()) + 1)
        return header

    def _row(self, text: str, out: _Rows) -> None:
        delim, spec, need = self.spec
        cells = next(csv.reader([text], delimiter=delim, skipinitialspace=True), [])
        if len(cells) < need:
            self.counts.add("malformed")
            return
        try:
            k, unit, f = spec["time"]
            if f is None:
                ns = int(np.datetime64(cells[k].strip().rstrip("Zz"), "ns").astype(np.int64))
            else:
                t = _number(cells[k], self.m.decimal) * f
                if not math.isfinite(t):
                    raise ValueError(cells[k])
                ns = self.cfg.t0_ns + int(round(t * 1e9))
            k, _, f = spec["voltage"]
            u = _number(cells[k], self.m.decimal) * f * self.m.voltage_scale + self.m.voltage_offset_v
            i = math.nan
            if "current" in spec:
                k, _, f = spec["current"]
                i = _number(cells[k], self.m.decimal) * f * self.m.current_sign
        except ValueError:
            self.counts.add("malformed")
            return
        out.extend([ns], [u], [i], "current" in spec)


def _decode(raw: bytes, first: bool) -> str:
    if first and raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8").rstrip("\r")
    except UnicodeDecodeError:
        return raw.decode("latin-1").rstrip("\r")


def _number(cell: str, decimal: str) -> float:
    c = cell.strip()
    if decimal == ",":
        c = c.replace(",", ".")
    return float(c) if c else math.nan


class _TdmsFollower:
    """The samples of one TDMS file (one inode): read again when it grew, new samples handed over."""

    def __init__(self, fh, path: Path, cfg: FileConfig, counts):
        self.fh, self.path, self.cfg, self.counts = fh, path, cfg, counts
        self.done = 0  # samples handed over
        self.consumed = 0  # file size at the last complete read
        self.broken: str | None = None

    def rows(self, out: _Rows) -> None:
        size = os.fstat(self.fh.fileno()).st_size
        if size == self.consumed:
            return
        try:  # the inode this follower holds, even after a rename (Linux /proc)
            data = read_tdms(Path(f"/proc/self/fd/{self.fh.fileno()}"), self.cfg.mapping, repair=True)
        except LogImportError as e:  # a segment still being written, or a mapping that does not fit
            self.counts.add("incomplete_reads")
            self.broken = str(e).replace(f"/proc/self/fd/{self.fh.fileno()}", str(self.path))
            return
        self.broken = None
        self.consumed = size
        n = data.t.size
        if n <= self.done:
            return
        t = data.t[self.done:n]
        t0 = data.t0_ns if data.absolute_time else self.cfg.t0_ns
        i = data.i[self.done:n] if data.i is not None else np.full(n - self.done, np.nan)
        out.extend(t0 + np.round(t * 1e9).astype(np.int64), data.u[self.done:n], i, data.i is not None)
        self.done = n


class FileSource(Source):
    """Rows of a logger file that is still being written, rotation and truncation survived."""

    kind = "file"

    def __init__(self, cfg: FileConfig):
        super().__init__()
        self.cfg = cfg
        self.path = Path(cfg.path).expanduser()
        m = cfg.mapping
        self.channel = m.voltage or "voltage"
        self._follower = None
        self._running = False
        self._held = _Rows()
        self._held_since = None
        self.period_s: float | None = None
        for k in ("rows", "malformed", "rotations", "truncations"):
            self.counts.add(k, 0)

    def open(self) -> None:
        """Check the mapping against the file if it is already there (a logger may start it later:
        :attr:`last_problem` then says the source waits for it); a folder that is not there is refused."""
        if not self._follow_current() and not self.path.parent.is_dir():
            raise SourceError(f"parameter file.path = {str(self.path)!r}: no folder {str(self.path.parent)!r} "
                              "(the logger's file must be in an existing folder)")
        if self._follower is not None:
            probe = _Rows()
            self._follower.rows(probe)  # raises SourceError for a header that does not fit the mapping
            if isinstance(self._follower, _TdmsFollower) and self._follower.broken and not probe.t:
                raise SourceError(f"file {self.path}: {self._follower.broken}")
            self._hold(probe)

    def _follow_current(self) -> bool:
        try:
            fh = open(self.path, "rb")
        except FileNotFoundError:
            return False
        except OSError as e:
            raise SourceError(f"parameter file.path = {str(self.path)!r}: cannot read it ({e})") from None
        cls = _CsvFollower if self.cfg.format == "csv" else _TdmsFollower
        self._follower = cls(fh, self.path, self.cfg, self.counts)
        return True

    def start(self) -> None:
        self._running = True

    def read(self, timeout_s: float) -> Block | None:
        deadline = time.monotonic() + timeout_s
        while self._running:
            rows = _Rows()
            self._poll(rows)
            self._hold(rows)
            block = self._release()
            if block is not None:
                return block
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            time.sleep(min(self.cfg.poll_period_s, left))
        return None

    def _poll(self, rows: _Rows) -> None:
        f = self._follower
        if f is None:
            if not self._follow_current():
                return
            f = self._follower
        f.rows(rows)
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            return  # renamed, the new file not there yet: keep the old one
        held = os.fstat(f.fh.fileno())
        if (st.st_ino, st.st_dev) != (held.st_ino, held.st_dev):
            f.rows(rows)  # the rest of the rotated file
            f.fh.close()
            self.counts.add("rotations")
            self._follower = None
            if self._follow_current():
                self._follower.rows(rows)
        elif held.st_size < f.consumed:
            self.counts.add("truncations")
            f.fh.seek(0)
            self._follower = type(f)(f.fh, self.path, self.cfg, self.counts)
            self._follower.rows(rows)

    def _hold(self, rows: _Rows) -> None:
        if rows.t:
            if not self._held.t:
                self._held_since = time.monotonic()
            self._held.extend(rows.t, rows.u, rows.i, rows.has_current)

    def _release(self) -> Block | None:
        """The held rows as a block; until the rate is known, wait for 3 rows (at most HOLD_S)."""
        h = self._held
        if not h.t:
            return None
        if self.period_s is None:
            if len(h.t) < 3 and time.monotonic() - self._held_since < HOLD_S:
                return None
            d = np.diff(np.array(h.t, dtype=np.int64)).astype(np.float64) * 1e-9  # ns since 1970: diff first
            d = d[d > 0]
            if d.size:
                self.period_s = float(np.median(d))
                self.rate_hz = 1.0 / self.period_s
        self._held = _Rows()
        self.counts.add("rows", len(h.t))
        return Block(np.array(h.t, dtype=np.int64), np.array(h.u, dtype=np.float64),
                     np.array(h.i, dtype=np.float64) if h.has_current else None, self.period_s)

    def stop(self) -> None:
        self._running = False

    def close(self) -> None:
        self._running = False
        if self._follower is not None:
            self._follower.fh.close()
            self._follower = None

    @property
    def last_problem(self) -> str:
        if self._follower is None:
            return f"waiting for {self.path}: no such file yet"
        return self._follower.broken or ""

    def status(self) -> dict:
        d = super().status()
        d.update(path=str(self.path), format=self.cfg.format,
                 following=self._follower is not None, problem=self.last_problem)
        return d
