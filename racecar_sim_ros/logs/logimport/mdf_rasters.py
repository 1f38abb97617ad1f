"""Channels of an MDF file in different channel groups (rasters), aligned onto the voltage's raster
(no ROS).

A logger (CANape, a DAQ with a CAN interface) records each rate in its own channel group: the
voltage at 1 kHz in one, the vehicle speed at 100 Hz in another. A current or speed channel named
in the mapping that is not in the voltage's group is looked up in the other groups; its samples are
*linearly interpolated onto the voltage's time stamps* (the groups' master times, both in s from the
file's start), over the span both cover: voltage samples before the first or after the last sample
of the other channel are cut (noted), never extrapolated. Groups that never overlap in time, a
group without a time master, or a voltage time that is not its group's master are refused, naming
the channel and the group.
"""
from __future__ import annotations

import numpy as np

from racecar_sim_ros.logs.logimport.logfile import LogImportError, LogMapping

ROLES_ELSEWHERE = ("current", "speed")


def find_elsewhere(mdf, g: int, names: list[str], m: LogMapping) -> dict[str, tuple[int, int]]:
    """Role -> (group, channel index) of the current / speed channels named in ``m`` that group
    ``g`` (the voltage's) does not have, but exactly one other group does."""
    out: dict[str, tuple[int, int]] = {}
    for role in ROLES_ELSEWHERE:
        want = getattr(m, role)
        if want is None or any(_same(n, want) for n in names):
            continue
        hits = [(gg, k) for gg in range(len(mdf.groups)) if gg != g
                for k, c in enumerate(mdf.groups[gg].channels) if _same(c.name, want)]
        if len(hits) == 1:
            out[role] = hits[0]
    return out


def _same(name: str, want) -> bool:
    return name.strip() == str(want).strip() or name.split("[")[0].strip() == str(want).strip()


def align(mdf, elsewhere: dict[str, tuple[int, int]], arrays: dict[str, np.ndarray], cols: dict[str, dict],
          read, where: str, notes: list[str]) -> np.ndarray:
    """Interpolate the channels of ``elsewhere`` onto ``arrays["time"]`` (the voltage group's master
    time) and cut every array to the span they all cover; returns the kept sample indices of the
    voltage's group. ``read(role, group, index)`` -> (samples in SI, timestamps [s], unit)."""
    if cols.get("time", {}).get("source") != "master channel":
        raise LogImportError(f"{where}: channels of other groups are aligned by their master times, and the time "
                             f"channel {cols['time']['name']!r} is not its group's master; leave out --time-column")
    t = arrays["time"]
    lo, hi = float(t[0]), float(t[-1])
    src = {}
    for role, (gg, k) in elsewhere.items():
        name = mdf.groups[gg].channels[k].name
        x, ts, unit = read(role, gg, k)
        if ts.size == 0:
            raise LogImportError(f"{where}: {role} channel {name!r} (MDF channel group {gg}) has no samples")
        if ts[0] > hi or ts[-1] < lo:
            raise LogImportError(f"{where}: {role} channel {name!r} is in MDF channel group {gg}, and its time "
                                 f"({ts[0]:g} .. {ts[-1]:g} s) and the voltage's ({t[0]:g} .. {t[-1]:g} s) never "
                                 "overlap: nothing to align")
        lo, hi = max(lo, float(ts[0])), min(hi, float(ts[-1]))
        src[role] = (name, gg, x, ts, unit)
    keep = np.flatnonzero((t >= lo) & (t <= hi))
    for role in list(arrays):
        arrays[role] = arrays[role][keep]
    for role, (name, gg, x, ts, unit) in src.items():
        arrays[role] = np.interp(arrays["time"], ts, x)
        cols[role] = {"name": name, "unit": unit, "group": gg, "aligned": "linear interpolation"}
        notes.append(f"{role} channel {name!r} (MDF channel group {gg}, {ts.size} samples) interpolated linearly "
                     f"onto the voltage's {keep.size} time stamps")
    cut = t.size - keep.size
    if cut:
        notes.append(f"{cut} voltage sample(s) outside the span of {', '.join(s[0] for s in src.values())!s} "
                     f"({lo:g} .. {hi:g} s) cut")
    return keep
