"""Reading an ASAM MDF logger file (MDF4 ``.mf4`` / MDF3 ``.mdf``, through asammdf) into
:class:`LoggerData` (format and mapping: see :mod:`racecar_sim_ros.logs.logimport`).

An MDF file holds channel groups; each group has a master channel (the time [s] of its samples)
and data channels with a unit each. The mapping is the one of TDMS: the voltage (and optional
current / speed / time) channel is named by ``LogMapping`` or recognised by name, the group by
``LogMapping.tdms_group`` (its acquisition name or its number, 0-based as asammdf counts) or found
as the only group with a matching voltage channel. The channels used are in that group (one
sample per channel at a common rate, as for TDMS), except a named current or speed channel in
another group (another raster): it is aligned onto the voltage's time stamps
(:mod:`.mdf_rasters`: linear interpolation over the span both cover). Without a time channel the time is the group's
master channel; the file header's start time is the absolute time of t = 0, as TDMS's
``wf_start_time``. Channel units (``V``, ``mV``, ...) are read from the file; a given unit that
contradicts one is an error. Values are the physical ones (the channel conversions applied).
"""
from __future__ import annotations

import datetime as _dt
import gc
from dataclasses import replace
import logging
import sys
from pathlib import Path

import numpy as np

from racecar_sim_ros.logs.logimport import mdf_rasters
from racecar_sim_ros.logs.logimport.logfile import (ROLES, LogImportError, LoggerData, LogMapping, logger_data,
                                                    normalize_unit, resolve_names, role_units, unit_factor, unit_for)

#: what an MDF file starts with (finalised file / MDF4 file not finalised by its writer)
MAGIC = (b"MDF     ", b"UnFinMF ")
_EPOCH = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)


def read_mdf(p: Path, m: LogMapping, repair: bool = False) -> LoggerData:
    """The channels of the MDF file ``p`` named by ``m`` (or recognised), in SI. ``repair`` accepts
    an MDF4 file its writer did not finalise (what asammdf can read of it, noted)."""
    mdf, notes = _open(p, repair)
    try:
        g = _pick_group(p, mdf, m)
        names = _group_names(mdf, g)
        where = f"{p}: MDF channel group {_group_label(mdf, g)}"
        master = mdf.masters_db.get(g)
        elsewhere = mdf_rasters.find_elsewhere(mdf, g, names, m)
        idx = _channel_roles(names, master, replace(m, **dict.fromkeys(elsewhere)), where)
        if master is not None and idx.get("time") == master:
            del idx["time"]  # the master channel (named like a time): read as the master
        cols: dict[str, dict] = {}
        arrays: dict[str, np.ndarray] = {}
        for role, k in idx.items():
            sig = mdf.get(names[k], group=g, index=k)
            arrays[role], unit = _numeric(role, names[k], sig.samples, sig.unit, m, where)
            cols[role] = {"name": names[k], "unit": unit}
            if role == "voltage" and "time" not in idx:
                arrays["time"], cols["time"] = _master_time(mdf, g, master, sig.timestamps, where)
        rows = np.arange(arrays["voltage"].size, dtype=np.int64)
        if elsewhere and arrays["voltage"].size:
            rows = mdf_rasters.align(mdf, elsewhere, arrays, cols, lambda *a: _other_raster(mdf, m, where, *a),
                                     where, notes)
        n = arrays["voltage"].size
        if n == 0:
            raise LogImportError(f"{where}: voltage channel {names[idx['voltage']]!r} has no samples")
        t0_ns = _start_ns(mdf)
        cols["group"] = {"name": _group_label(mdf, g), "index": g}
        return logger_data(str(p), "mdf", arrays, cols, m, t0_ns or 0, t0_ns is not None, rows, notes)
    finally:
        mdf.close()


def _other_raster(mdf, m: LogMapping, where: str, role: str, g: int, k: int):
    """(samples in SI, master time [s], unit) of channel ``k`` of another group ``g``."""
    ch = mdf.groups[g].channels[k]
    there = f"{where} ({role} channel {ch.name!r} in group {_group_label(mdf, g)})"
    sig = mdf.get(ch.name, group=g, index=k)
    x, unit = _numeric(role, ch.name, sig.samples, sig.unit, m, there)
    t, _ = _master_time(mdf, g, mdf.masters_db.get(g), sig.timestamps, there)
    return x, t, unit


def _open(p: Path, repair: bool):
    """(the asammdf MDF object, notes). A file that is no MDF is refused before asammdf opens it."""
    try:
        from asammdf import MDF
    except ImportError as e:  # pragma: no cover (pinned in requirements.txt)
        raise LogImportError(f"{p}: reading MDF needs asammdf (pip install asammdf): {e}") from None
    with open(p, "rb") as fh:
        head = fh.read(8)
    if head not in MAGIC:
        raise LogImportError(f"{p}: not an ASAM MDF file (it starts with {head!r}); expected an MDF3/MDF4 file "
                             "starting with 'MDF     '")
    notes = []
    if head == MAGIC[1]:
        if not repair:
            raise LogImportError(f"{p}: the MDF4 file was not finalised by its writer (header 'UnFinMF'); the "
                                 "logger may have been stopped while writing. Pass repair to import the readable "
                                 "part (reported)")
        notes.append("MDF4 file not finalised by its writer: the readable part imported")
    quiet, hook = logging.getLogger("asammdf"), sys.unraisablehook
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    # a half-built MDF object of a damaged file fails again in its __del__: not the user's business
    sys.unraisablehook = lambda _u: None
    mdf, err = None, None
    try:
        try:
            mdf = MDF(str(p))
        except Exception as e:  # asammdf raises MdfException, struct.error, ... for damaged files
            err = f"{type(e).__name__}: {e}"
        gc.collect()
    finally:
        quiet.setLevel(level)
        sys.unraisablehook = hook
    if mdf is None:
        raise LogImportError(f"{p}: not a readable MDF file ({err})")
    return mdf, notes


def _group_names(mdf, g: int) -> list[str]:
    return [c.name for c in mdf.groups[g].channels]


def _group_label(mdf, g: int) -> str:
    name = getattr(mdf.groups[g].channel_group, "acq_name", "") or ""
    return f"{g} ({name!r})" if name else f"{g}"


def _data_groups(mdf) -> list[int]:
    """Groups with at least one channel besides the master."""
    out = []
    for g in range(len(mdf.groups)):
        master = mdf.masters_db.get(g)
        if any(k != master for k in range(len(mdf.groups[g].channels))):
            out.append(g)
    return out


def _pick_group(p: Path, mdf, m: LogMapping) -> int:
    """The named group (acquisition name or number), the only one, or the only one with a matching voltage."""
    groups = _data_groups(mdf)
    labels = ", ".join(_group_label(mdf, g) for g in groups) or "none"
    if not groups:
        raise LogImportError(f"{p}: the MDF file has no channel group with data channels; expected a group with a "
                             "voltage channel")
    if m.tdms_group is not None:
        want = str(m.tdms_group).strip()
        hits = [g for g in groups if (getattr(mdf.groups[g].channel_group, "acq_name", "") or "") == want]
        if not hits and want.isdigit() and int(want) in groups:
            hits = [int(want)]
        if len(hits) != 1:
            raise LogImportError(f"{p}: MDF channel group {want!r} {'not found' if not hits else 'is ambiguous'}; "
                                 f"groups present (number (acquisition name)): {labels}")
        return hits[0]
    if len(groups) == 1:
        return groups[0]
    fits = []
    for g in groups:  # by the voltage (and time): current and speed may be in other groups (mdf_rasters)
        try:
            resolve_names(_group_names(mdf, g), replace(m, current=None, speed=None), "channel", "",
                          required=("voltage",))
            fits.append(g)
        except LogImportError:
            pass
    if len(fits) != 1:
        raise LogImportError(f"{p}: {len(groups)} MDF channel groups ({labels}) and "
                             f"{'none' if not fits else 'more than one'} has a matching voltage channel; name the "
                             "group (its number or acquisition name): LogMapping.tdms_group / --tdms-group")
    return fits[0]


def _channel_roles(names: list[str], master: int | None, m: LogMapping, where: str) -> dict[str, int]:
    """Role -> channel index in the group; a single channel left besides the master is the voltage."""
    idx = resolve_names(names, m, "channel", where, required=())
    if "voltage" not in idx:
        rest = [k for k in range(len(names)) if k not in idx.values() and k != master]
        if len(rest) == 1 and m.voltage is None:
            idx["voltage"] = rest[0]  # the only data channel
        else:
            resolve_names(names, m, "channel", where, required=("voltage",))  # raises, listing the channels
    return {role: idx[role] for role in ROLES if role in idx}


def _numeric(role: str, name: str, data, declared_raw: str, m: LogMapping, where: str) -> tuple[np.ndarray, str]:
    """(the channel in SI, its unit) of a numeric channel; the file's unit is checked against the given one."""
    data = np.asarray(data)
    if not (np.issubdtype(data.dtype, np.number) or data.dtype == bool):
        raise LogImportError(f"{where}: {role} channel {name!r} holds {data.dtype} data (text or structures); "
                             "expected numbers")
    declared = None
    if declared_raw:
        try:
            declared = normalize_unit(role, declared_raw)
        except LogImportError:
            if getattr(m, f"{role}_unit") is None:
                raise LogImportError(f"{where}: {role} channel {name!r} has unit {declared_raw!r}, not a {role} "
                                     f"unit ({', '.join(role_units(role))}); pass the {role} unit") from None
    unit = unit_for(role, getattr(m, f"{role}_unit"), declared, name, where)
    if unit == "datetime":
        raise LogImportError(f"{where}: time channel {name!r} holds numbers, not date-times; pass a numeric time "
                             "unit (s, ms, us, ns)")
    return np.asarray(data, dtype=np.float64) * unit_factor(role, unit), unit


def _master_time(mdf, g: int, master: int | None, timestamps, where: str) -> tuple[np.ndarray, dict]:
    """(time [s], its column record) from the group's master channel (a time master, unit s)."""
    if master is None:
        raise LogImportError(f"{where}: no master channel and no time channel; name the time channel")
    ch = mdf.groups[g].channels[master]
    sync = getattr(ch, "sync_type", 1)
    if sync not in (0, 1):  # MDF4: 1 time, 2 angle, 3 distance, 4 index
        kind = {2: "an angle", 3: "a distance", 4: "an index"}.get(sync, f"sync type {sync}")
        raise LogImportError(f"{where}: the master channel {ch.name!r} is {kind}, not a time; name the time channel")
    return np.asarray(timestamps, dtype=np.float64), {"name": ch.name, "unit": "s", "source": "master channel"}


def _start_ns(mdf) -> int | None:
    """The header's start time in ns since the epoch (None when the file has none)."""
    st = getattr(mdf.header, "start_time", None)
    if not isinstance(st, _dt.datetime):
        return None
    if st.tzinfo is None:
        st = st.replace(tzinfo=_dt.timezone.utc)
    d = st - _EPOCH
    ns = (d.days * 86400 + d.seconds) * 1_000_000_000 + d.microseconds * 1000
    return ns if ns > 0 else None
