"""Tracks: the centre line as curvature and elevation over the distance along it (docs/laps.md).

A track file (YAML, config/tracks/*.yaml) gives either ``segments`` (what a person writes:
straights and arcs, each with the height it rises) or ``stations`` (what a GPS import writes:
``s_m``, ``curvature_per_m`` and ``elevation_m`` lists). Both become a :class:`Track` sampled every
:data:`STATION_STEP_M` or finer, with the plan view (x, y, heading) integrated from the curvature.
A ``closed: true`` track must end where it starts (position, heading and height), within
:data:`CLOSURE_TOL`. Every refusal is one :class:`TrackError` line naming the file, the key, the
value and what is allowed.

Curvature is positive to the left (1/m); the grade is dz/ds (rise over distance along the line).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from racecar_sim_ros.model.errors import ParameterError
from racecar_sim_ros.model.params import config_path, read_config_yaml


class TrackError(ParameterError):
    """A track that cannot be used: one line naming the file, the key, the value, what is allowed."""


#: longest station step (m) of a track built from segments
STATION_STEP_M = 0.5
#: a closed track's end must meet its start within this fraction of its length (position and
#: height) and within this many radians (heading, modulo 2*pi)
CLOSURE_TOL = 0.01
#: the tightest radius (m) and the steepest grade (rise/run) a track may have
MIN_RADIUS_M = 1.0
MAX_GRADE = 0.5
_TOP = ("name", "description", "closed", "segments", "stations")
_SEGMENT_KEYS = {"straight_m": "length of a straight (m)", "arc_radius_m": "radius of an arc (m)",
                 "angle_deg": "turn of an arc (deg, positive left)", "rise_m": "height gained over the segment (m)"}


@dataclass(frozen=True)
class Track:
    """A centre line sampled at stations s (m): curvature (1/m, left positive) and elevation (m)."""

    name: str
    s: np.ndarray
    curvature: np.ndarray
    elevation: np.ndarray
    closed: bool
    source: str = "<track>"

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @cached_property
    def grade(self) -> np.ndarray:
        """dz/ds at the stations (one-sided at the ends; computed once: a lap reads it twice)."""
        return np.gradient(self.elevation, self.s)

    def plan(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading) at the stations from (0, 0), heading 0: the curvature of the interval
        (s[i-1], s[i]] is the value at s[i] (exact for segments; for smooth data the turn's error
        telescopes to the ends' curvature difference x ds/2)."""
        ds = np.diff(self.s)
        heading = np.concatenate(([0.0], np.cumsum(self.curvature[1:] * ds)))
        # per interval: the chord of an arc turning by dh over ds (exact for constant curvature)
        dh = np.diff(heading)
        hm = 0.5 * (heading[1:] + heading[:-1])
        chord = ds * np.sinc(dh / (2.0 * np.pi))
        x = np.concatenate(([0.0], np.cumsum(chord * np.cos(hm))))
        y = np.concatenate(([0.0], np.cumsum(chord * np.sin(hm))))
        return x, y, heading

    def at(self, s: float | np.ndarray, name: str) -> float | np.ndarray:
        """Station quantity ``name`` (curvature, elevation, grade) linearly interpolated at s (m; a
        closed track wraps around)."""
        q = {"curvature": self.curvature, "elevation": self.elevation, "grade": self.grade}[name]
        s = np.asarray(s, dtype=float)
        if self.closed:
            s = np.mod(s, self.length)
        return np.interp(s, self.s, q)


def _where(source: str, key: str) -> str:
    return f"{source}: {key}"


def _num(value: Any, source: str, key: str, allowed: str, lo: float = -math.inf, hi: float = math.inf,
         lo_open: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok:
        v = float(value)
        ok = (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        raise TrackError(f"{_where(source, key)} = {value!r} is not allowed; allowed {allowed}")
    return float(value)


def _from_segments(segs: Any, source: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not isinstance(segs, list) or not segs:
        raise TrackError(f"{_where(source, 'segments')} = {segs!r:.60} is not allowed; allowed a non-empty list of "
                         "{straight_m, rise_m} or {arc_radius_m, angle_deg, rise_m} mappings")
    s_all, k_all, z_all = [0.0], [0.0], [0.0]
    for i, seg in enumerate(segs):
        key = f"segments[{i}]"
        if not isinstance(seg, Mapping) or not seg:
            raise TrackError(f"{_where(source, key)} = {seg!r:.60} is not allowed; allowed a mapping of "
                             + ", ".join(_SEGMENT_KEYS))
        unknown = [k for k in seg if k not in _SEGMENT_KEYS]
        if unknown:
            raise TrackError(f"{_where(source, key)}: unknown key {unknown[0]!r}; allowed " + ", ".join(_SEGMENT_KEYS))
        straight = "straight_m" in seg
        arc = "arc_radius_m" in seg and "angle_deg" in seg
        if straight == arc or (straight and ("arc_radius_m" in seg or "angle_deg" in seg)):
            raise TrackError(f"{_where(source, key)} = {dict(seg)!r:.80} is not allowed; allowed either straight_m "
                             "or both arc_radius_m and angle_deg")
        if straight:
            length = _num(seg["straight_m"], source, key + ".straight_m", "> 0 m", 0.0, 1e6, lo_open=True)
            kappa = 0.0
        else:
            r = _num(seg["arc_radius_m"], source, key + ".arc_radius_m", f">= {MIN_RADIUS_M:g} m", MIN_RADIUS_M, 1e6)
            ang = _num(seg["angle_deg"], source, key + ".angle_deg", "a turn in [-720, 720] deg, not 0", -720, 720)
            if ang == 0.0:
                raise TrackError(f"{_where(source, key + '.angle_deg')} = 0 is not allowed; allowed a turn in "
                                 "[-720, 720] deg, not 0 (use straight_m)")
            length = r * math.radians(abs(ang))
            kappa = math.copysign(1.0 / r, ang)
        rise = _num(seg.get("rise_m", 0.0), source, key + ".rise_m",
                    f"|rise_m| <= {MAX_GRADE:g} x the segment's length", -MAX_GRADE * length, MAX_GRADE * length)
        n = max(1, math.ceil(length / STATION_STEP_M))
        u = np.arange(1, n + 1) / n
        s0, z0 = s_all[-1], z_all[-1]
        # the curvature steps at the segment's start: the stations after it carry the new value
        if i == 0:
            k_all[0] = kappa
        s_all.extend(s0 + length * u)
        k_all.extend([kappa] * n)
        # height: a smooth S (zero grade at both ends) so the grade has no jumps between segments
        z_all.extend(z0 + rise * (0.5 - 0.5 * np.cos(math.pi * u)))
    return np.array(s_all), np.array(k_all), np.array(z_all)


def _from_stations(st: Any, source: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cols = ("s_m", "curvature_per_m", "elevation_m")
    if not isinstance(st, Mapping) or set(st) != set(cols):
        got = sorted(st) if isinstance(st, Mapping) else st
        raise TrackError(f"{_where(source, 'stations')} = {got!r:.60} is not allowed; allowed a mapping of the lists "
                         + ", ".join(cols))
    arrs = []
    for c in cols:
        v = st[c]
        if (not isinstance(v, list) or len(v) < 2
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
            raise TrackError(f"{_where(source, 'stations.' + c)} = {v!r:.60} is not allowed; allowed a list of at "
                             "least 2 numbers")
        a = np.asarray(v, dtype=float)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise TrackError(f"{_where(source, f'stations.{c}[{bad[0]}]')} = {float(a[bad[0]])!r} is not allowed; "
                             "allowed a finite number")
        arrs.append(a)
    s, k, z = arrs
    if not (len(s) == len(k) == len(z)):
        raise TrackError(f"{_where(source, 'stations')}: lists of {len(s)}, {len(k)}, {len(z)} values are not "
                         "allowed; allowed three lists of the same length")
    if s[0] != 0.0 or np.any(np.diff(s) <= 0):
        i = 0 if s[0] != 0.0 else int(np.flatnonzero(np.diff(s) <= 0)[0]) + 1
        raise TrackError(f"{_where(source, f'stations.s_m[{i}]')} = {float(s[i])!r} is not allowed; allowed s_m starting "
                         "at 0 and strictly increasing")
    tight = np.flatnonzero(np.abs(k) > 1.0 / MIN_RADIUS_M)
    if tight.size:
        raise TrackError(f"{_where(source, f'stations.curvature_per_m[{tight[0]}]')} = {float(k[tight[0]])!r} is not "
                         f"allowed; allowed |curvature| <= {1.0 / MIN_RADIUS_M:g} 1/m (radius >= {MIN_RADIUS_M:g} m)")
    g = np.abs(np.diff(z) / np.diff(s))
    steep = np.flatnonzero(g > MAX_GRADE)
    if steep.size:
        i = int(steep[0]) + 1
        raise TrackError(f"{_where(source, f'stations.elevation_m[{i}]')} = {float(z[i])!r} is not allowed; allowed a "
                         f"grade |dz/ds| <= {MAX_GRADE:g} (here {g[steep[0]]:.3g})")
    return s, k, z


def _check_closed(t: Track) -> None:
    x, y, h = t.plan()
    L = t.length
    gap = math.hypot(x[-1] - x[0], y[-1] - y[0])
    turn = (h[-1] - h[0]) / (2 * math.pi)
    if gap > CLOSURE_TOL * L or abs(turn - round(turn)) * 2 * math.pi > CLOSURE_TOL or round(turn) == 0:
        raise TrackError(f"{t.source}: closed = true but the line ends {gap:.3g} m from its start turned by "
                         f"{math.degrees(h[-1] - h[0]):.1f} deg; allowed an end within {CLOSURE_TOL * L:.3g} m "
                         f"({CLOSURE_TOL:g} x length) of the start, turned by a whole number of full turns (not 0)")
    dz = abs(t.elevation[-1] - t.elevation[0])
    if dz > CLOSURE_TOL * L:
        raise TrackError(f"{t.source}: closed = true but the line ends {dz:.3g} m above or below its start; allowed "
                         f"within {CLOSURE_TOL * L:.3g} m")


def track_from_dict(data: Any, source: str = "<dict>") -> Track:
    """A :class:`Track` from a track file's data (see the module docstring)."""
    if not isinstance(data, Mapping):
        raise TrackError(f"{source}: the file holds {type(data).__name__}; allowed a mapping with the keys "
                         + ", ".join(_TOP))
    unknown = [k for k in data if k not in _TOP]
    if unknown:
        raise TrackError(f"{source}: unknown key {unknown[0]!r}; allowed " + ", ".join(_TOP))
    if ("segments" in data) == ("stations" in data):
        raise TrackError(f"{source}: segments and stations: {'both' if 'segments' in data else 'neither'} given; "
                         "allowed exactly one of them")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name.strip():
        raise TrackError(f"{_where(source, 'name')} = {name!r} is not allowed; allowed a non-empty text")
    closed = data.get("closed", False)
    if not isinstance(closed, bool):
        raise TrackError(f"{_where(source, 'closed')} = {closed!r} is not allowed; allowed true or false")
    if "segments" in data:
        s, k, z = _from_segments(data["segments"], source)
    else:
        s, k, z = _from_stations(data["stations"], source)
    t = Track(name.strip(), s, k, z, closed, source)
    if closed:
        _check_closed(t)
    return t


def track_path(name_or_path: str | Path) -> Path:
    """A shipped track by name (config/tracks/NAME.yaml) or a file path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    try:
        return config_path(f"tracks/{name_or_path}.yaml")
    except FileNotFoundError:
        raise TrackError(f"track {str(name_or_path)!r}: no such file and no shipped track of that name; allowed a "
                         "YAML path or one of " + ", ".join(shipped_tracks())) from None


def shipped_tracks() -> list[str]:
    """Names of the tracks in config/tracks/."""
    try:
        folder = config_path("tracks/oval.yaml").parent
    except FileNotFoundError:
        return []
    return sorted(p.stem for p in folder.glob("*.yaml"))


def load_track(name_or_path: str | Path) -> Track:
    """Load a track file (or a shipped track by name); :class:`TrackError` for any bad file."""
    p = track_path(name_or_path)
    return track_from_dict(read_config_yaml(p, TrackError, "track file"), source=str(p))


def track_to_dict(t: Track) -> dict[str, Any]:
    """The stations form of a track (what :func:`load_track` reads back)."""
    return {"name": t.name, "closed": t.closed,
            "stations": {"s_m": [round(float(x), 4) for x in t.s],
                         "curvature_per_m": [round(float(x), 7) for x in t.curvature],
                         "elevation_m": [round(float(x), 4) for x in t.elevation]}}
