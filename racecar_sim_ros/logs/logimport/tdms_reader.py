"""Reading an NI TDMS logger file (npTDMS) into :class:`LoggerData` (format: see
:mod:`racecar_sim_ros.logs.logimport`). A waveform whose ``wf_start_time`` is LabVIEW's unset
start (1904-01-01, the TDMS epoch) has relative time, as a CSV without a start."""
from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import numpy as np

from racecar_sim_ros.logs.logimport.logfile import (ROLES, LogImportError, LoggerData, LogMapping, logger_data,
                                                    normalize_unit, resolve_names, role_units, unit_factor, unit_for)

#: a TDMS time stamp of zero: the waveform start LabVIEW writes when none was set
LABVIEW_UNSET = np.datetime64("1904-01-01T00:00:00", "us")


class _CaptureWarnings(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def read_tdms(p: Path, m: LogMapping, repair: bool, leave_out_empty: bool = False) -> LoggerData:
    """The channels of the TDMS file ``p`` named by ``m`` (or recognised), in SI. ``repair``: accept
    an incomplete last segment (npTDMS reads what is there, so the channels differ in length: every
    channel is cut to the common length, counted) and channels a few samples apart in length (cut,
    counted). ``leave_out_empty`` (with ``repair``; the import, not a follower of a file still being
    written): a current or speed channel without a readable sample is left out, noted, instead of
    cutting everything to nothing."""
    f, notes, incomplete = _open(p, repair)
    group = _pick_group(p, f, m)
    channels = group.channels()
    cnames = [c.name for c in channels]
    where = f"{p}: TDMS group {group.name!r}"
    if not channels:
        raise LogImportError(f"{where} has no channels; expected a voltage channel")
    idx = _channel_roles(cnames, m, where)
    vch = channels[idx["voltage"]]
    truncated: dict[str, int] = {}
    n = _common_length(channels, idx, where, repair, repair and incomplete, repair and leave_out_empty, notes,
                       truncated)
    if n == 0:
        raise LogImportError(f"{where}: voltage channel {vch.name!r} has no samples")
    cols: dict[str, dict] = {}
    arrays: dict[str, np.ndarray] = {}
    t0_ns, absolute = 0, False
    for role, k in idx.items():
        ch = channels[k]
        data = np.asarray(ch[:n] if len(ch) != n else ch.data)
        if role == "time" and np.issubdtype(data.dtype, np.datetime64):
            arrays[role], t0_ns = _datetime_channel(ch, data, m, where)
            absolute = True
            cols[role] = {"name": ch.name, "unit": "datetime"}
        else:
            arrays[role], unit = _numeric_channel(role, ch, data, m, where)
            cols[role] = {"name": ch.name, "unit": unit}
    if "time" not in arrays:
        arrays["time"], cols["time"], wf_t0 = _waveform_time(vch, n, cnames, where)
        if wf_t0 is not None:
            t0_ns, absolute = wf_t0, True
        elif cols["time"]["labview_unset"]:
            notes.append(f"voltage channel {vch.name!r}: wf_start_time is 1904-01-01T00:00:00, LabVIEW's unset start "
                         "time: the time is relative (pass a start_time for absolute stamps)")
    cols["group"] = {"name": group.name}
    return logger_data(str(p), "tdms", arrays, cols, m, t0_ns, absolute, np.arange(n, dtype=np.int64), notes,
                       truncated)


def _open(p: Path, repair: bool):
    """(the TdmsFile, notes, whether npTDMS found it incomplete); npTDMS's warnings about a damaged
    file are an error unless ``repair``."""
    try:
        from nptdms import TdmsFile
    except ImportError as e:  # pragma: no cover (pinned in requirements.txt)
        raise LogImportError(f"{p}: reading TDMS needs npTDMS (pip install nptdms): {e}") from None
    cap = _CaptureWarnings()
    lg = logging.getLogger("nptdms")
    lg.addHandler(cap)
    propagate, lg.propagate = lg.propagate, False  # reported once, in the notes or the error, not on stderr too
    console = getattr(getattr(sys.modules.get("nptdms.log"), "log_manager", None), "console_handler", None)
    level = console.level if console is not None else None
    if console is not None:
        console.setLevel(logging.CRITICAL + 1)  # npTDMS's own stderr handler on each of its module loggers
    try:
        f = TdmsFile.read(str(p))
    except Exception as e:  # npTDMS raises ValueError/KeyError/struct.error/... for damaged files
        raise LogImportError(f"{p}: not a readable TDMS file ({type(e).__name__}: {e}); expected an NI TDMS "
                             "file (segments starting with 'TDSm')") from None
    finally:
        lg.removeHandler(cap)
        lg.propagate = propagate
        if console is not None:
            console.setLevel(level)
    notes = []
    if cap.messages:
        msg = "; ".join(dict.fromkeys(cap.messages))
        if not repair:
            raise LogImportError(f"{p}: the TDMS file is incomplete or damaged ({msg}); the logger may have been "
                                 "stopped while writing. Pass repair to import the readable part (reported)")
        notes.append(f"TDMS file incomplete, readable part imported: {msg}")
    return f, notes, bool(cap.messages)


def _pick_group(p: Path, f, m: LogMapping):
    """The named group, the only one, or the only one with a matching voltage channel."""
    groups = f.groups()
    gnames = [g.name for g in groups]
    if not groups:
        raise LogImportError(f"{p}: the TDMS file has no groups (empty or truncated file); expected a group with "
                             "a voltage channel")
    if m.tdms_group is not None:
        if m.tdms_group not in gnames:
            raise LogImportError(f"{p}: TDMS group {m.tdms_group!r} not found; groups present: "
                                 f"{', '.join(repr(g) for g in gnames)}")
        return f[m.tdms_group]
    if len(groups) == 1:
        return groups[0]
    fits = []
    for g in groups:
        try:
            resolve_names([c.name for c in g.channels()], m, "channel", "", required=("voltage",))
            fits.append(g)
        except LogImportError:
            pass
    if len(fits) != 1:
        raise LogImportError(f"{p}: {len(groups)} TDMS groups ({', '.join(repr(g) for g in gnames)}) and "
                             f"{'none' if not fits else 'more than one'} has a matching voltage channel; "
                             "name the group: LogMapping.tdms_group / --tdms-group")
    return fits[0]


def _channel_roles(cnames: list[str], m: LogMapping, where: str) -> dict[str, int]:
    """Role -> channel index, in the order of ROLES; a single unnamed channel left is the voltage."""
    idx = resolve_names(cnames, m, "channel", where, required=())
    if "voltage" not in idx:
        rest = [k for k in range(len(cnames)) if k not in idx.values()]
        if len(rest) == 1 and m.voltage is None:
            idx["voltage"] = rest[0]  # the only channel left
        else:
            resolve_names(cnames, m, "channel", where, required=("voltage",))  # raises, listing the channels
    return {role: idx[role] for role in ROLES if role in idx}


def _common_length(channels, idx: dict[str, int], where: str, repair: bool, cut: bool, leave_out_empty: bool,
                   notes: list[str], truncated: dict[str, int]) -> int:
    """The number of samples of every channel used. ``cut`` (repair of an incomplete file): cut to the
    common length (``leave_out_empty``: an empty current / speed channel is left out of ``idx``,
    noted); ``repair`` of a complete file: cut only when the channels are at most a few samples
    apart. The samples cut are counted in ``truncated`` (channel -> samples)."""
    lengths = {role: len(channels[k]) for role, k in idx.items()}
    if len(set(lengths.values())) <= 1:
        return len(channels[idx["voltage"]])
    desc = ", ".join(f"{role} {channels[k].name!r}: {lengths[role]}" for role, k in idx.items())
    close = max(lengths.values()) - min(lengths.values()) <= max(2, 0.01 * max(lengths.values()))
    if not (cut or (repair and close)):
        raise LogImportError(f"{where}: the channels have different lengths ({desc}); expected one sample per "
                             "channel at a common rate (channels at different rates are not supported: export "
                             "them at one rate)" + ("" if repair else "; a truncated last segment can be cut "
                                                    "with repair"))
    for role in ("current", "speed") if leave_out_empty else ():
        if lengths.get(role) == 0 and max(lengths.values()) > 0:
            notes.append(f"{role} channel {channels[idx[role]].name!r} has no sample in the readable part of the "
                         f"file: imported without the {role}")
            del idx[role], lengths[role]
    n = min(lengths.values())
    if n == 0:
        empty = ", ".join(f"{role} channel {channels[idx[role]].name!r}" for role in lengths if lengths[role] == 0)
        raise LogImportError(f"{where}: the readable part of the incomplete file has no sample of the {empty} "
                             f"({desc}); expected samples of the time and voltage channels (of the current and "
                             "speed channels too, unless they are left out)")
    for role, k in idx.items():
        if lengths[role] > n:
            truncated[channels[k].name] = lengths[role] - n
    if truncated:
        notes.append(f"channels of different lengths ({desc}) cut to the common length of {n} samples")
    return n


def _declared(role: str, ch, m: LogMapping, where: str) -> str | None:
    """The unit a numeric channel's ``unit_string`` declares (None: none, or not a unit but one was given)."""
    us = ch.properties.get("unit_string")
    if not us:
        return None
    try:
        return normalize_unit(role, us)
    except LogImportError:
        if getattr(m, f"{role}_unit") is None:
            raise LogImportError(f"{where}: {role} channel {ch.name!r} has unit_string {us!r}, not a "
                                 f"{role} unit ({', '.join(role_units(role))}); pass the {role} unit") from None
    return None


def _datetime_channel(ch, data: np.ndarray, m: LogMapping, where: str) -> tuple[np.ndarray, int]:
    """(time [s] from the first sample, the first sample in ns since the epoch) of a date-time channel."""
    if m.time_unit not in (None, "datetime"):
        raise LogImportError(f"{where}: time channel {ch.name!r} holds date-times, but time unit {m.time_unit!r} "
                             "was given; expected time unit datetime (or none)")
    ns = data.astype("datetime64[ns]").astype(np.int64)
    if np.any(data != data):  # NaT
        kk = int(np.flatnonzero(data != data)[0])
        raise LogImportError(f"{where}: time channel {ch.name!r} sample {kk} is NaT; expected a date-time")
    return (ns - ns[0]).astype(np.float64) * 1e-9, int(ns[0])


def _numeric_channel(role: str, ch, data: np.ndarray, m: LogMapping, where: str) -> tuple[np.ndarray, str]:
    """(the channel in SI, its unit) of a numeric channel."""
    declared = _declared(role, ch, m, where)
    if not (np.issubdtype(data.dtype, np.number) or data.dtype == bool):
        raise LogImportError(f"{where}: {role} channel {ch.name!r} holds {data.dtype} data; expected numbers")
    unit = unit_for(role, getattr(m, f"{role}_unit"), declared, ch.name, where)
    if unit == "datetime":
        raise LogImportError(f"{where}: time channel {ch.name!r} holds numbers, not date-times; pass a numeric "
                             "time unit (s, ms, us, ns)")
    return np.asarray(data, dtype=np.float64) * unit_factor(role, unit), unit


def _waveform_time(vch, n: int, cnames: list[str], where: str) -> tuple[np.ndarray, dict, int | None]:
    """(time [s], its column record, absolute start in ns or None) from the voltage channel's waveform
    properties (wf_increment, wf_start_offset, wf_start_time)."""
    props = vch.properties
    inc = props.get("wf_increment")
    if inc is None:
        raise LogImportError(f"{where}: voltage channel {vch.name!r} has no time: no wf_increment property and no "
                             f"time channel (properties present: {', '.join(props) or 'none'}; channels: "
                             f"{', '.join(repr(c) for c in cnames)}); name the time channel")
    inc = float(inc)
    if not (math.isfinite(inc) and inc > 0):
        raise LogImportError(f"{where}: voltage channel {vch.name!r} wf_increment = {inc!r}; expected a sample "
                             "period > 0 s")
    off = float(props.get("wf_start_offset", 0.0) or 0.0)
    t = off + inc * np.arange(n, dtype=np.float64)
    st = props.get("wf_start_time")
    t0_ns = None
    if isinstance(st, np.datetime64) and not np.isnat(st) and st != LABVIEW_UNSET:
        t0_ns = int(st.astype("datetime64[ns]").astype(np.int64))
    col = {"name": None, "source": "waveform properties", "wf_increment": inc, "wf_start_offset": off,
           "wf_start_time": None if t0_ns is None else str(st), "labview_unset": st == LABVIEW_UNSET}
    return t, col, t0_ns
