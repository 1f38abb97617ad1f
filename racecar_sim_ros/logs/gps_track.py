"""A track from a logged GPS trace: sensor_msgs/NavSatFix in a ROS 2 MCAP, or a CSV of lat/lon/alt.

Projection: the local tangent plane at the trace's mean position (east, north, up), WGS84 radii
of curvature there (meridional M and prime vertical N): x = N*cos(lat0)*dlon, y = M*dlat, z = alt.
Over a few km its distortion is below 1e-6 of the distances, far below GPS noise. Smoothing: a
cubic smoothing spline of x, y, z over the chord distance (scipy's ``splprep``, periodic for a
closed loop) with the smoothing factor 2*n*sigma^2 for the stated horizontal GPS noise sigma (per axis). The curvature
is the spline's (x'y'' - y'x'')/(x'^2 + y'^2)^1.5; the residual (RMS horizontal distance of the
fixes to the smoothed line) is stated with the track. No ROS imports (mcap_ros2 decodes the CDR).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.interpolate import splev, splprep

from racecar_sim_ros.logs.mcap_io import read_messages
from racecar_sim_ros.logs.mcap_reader import McapFormatError
from racecar_sim_ros.model.track import Track, TrackError

NAVSATFIX = "sensor_msgs/msg/NavSatFix"
#: WGS84 ellipsoid
A_WGS84 = 6378137.0
E2_WGS84 = 6.69437999014e-3
#: NavSatFix status.status of a fix with no position (STATUS_NO_FIX)
NO_FIX = -1
_LAT = ("lat", "latitude", "lat_deg", "latitude_deg")
_LON = ("lon", "long", "longitude", "lon_deg", "longitude_deg")
_ALT = ("alt", "altitude", "alt_m", "altitude_m", "elevation_m")


@dataclass(frozen=True)
class GpsTrack:
    """An imported track and how well the smoothed line fits the fixes."""

    track: Track
    residual_m: float  # RMS horizontal distance of the fixes to the smoothed line
    fixes: int
    xy: np.ndarray  # (n, 2) projected fixes (m)


def project(lat_deg: np.ndarray, lon_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(east, north) in m on the tangent plane at the mean position (see the module docstring)."""
    lat0 = math.radians(float(np.mean(lat_deg)))
    lon0 = float(np.mean(lon_deg))
    w = math.sqrt(1.0 - E2_WGS84 * math.sin(lat0) ** 2)
    n_rad = A_WGS84 / w
    m_rad = A_WGS84 * (1.0 - E2_WGS84) / w ** 3
    x = n_rad * math.cos(lat0) * np.radians(np.asarray(lon_deg) - lon0)
    y = m_rad * np.radians(np.asarray(lat_deg) - math.degrees(lat0))
    return x, y


def read_navsatfix_mcap(path: str | Path, topic: str | None = None) -> np.ndarray:
    """(n, 3) lat, lon, alt of the NavSatFix messages of an MCAP (fixes without a position and
    NaN fixes left out). One topic: ``topic``, or the only NavSatFix topic of the file."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    p = Path(path)
    rows, topics, decoder = [], set(), None
    for m in read_messages(p):
        if m.type_name != NAVSATFIX or (topic is not None and m.topic != topic):
            continue
        topics.add(m.topic)
        if len(topics) > 1:
            raise TrackError(f"{p}: NavSatFix on {sorted(topics)}; allowed one topic (give --topic)")
        if decoder is None:
            decoder = DecoderFactory().decoder_for("cdr", Schema(id=1, name=m.type_name, encoding="ros2msg",
                                                                  data=m.schema_text.encode()))
        msg = decoder(m.data)
        if msg.status.status == NO_FIX:
            continue
        rows.append((msg.latitude, msg.longitude, msg.altitude))
    if not rows:
        where = f"topic {topic!r}" if topic else "any topic"
        raise TrackError(f"{p}: no {NAVSATFIX} fixes on {where}; allowed an MCAP with NavSatFix messages")
    a = np.asarray(rows, dtype=float)
    return a[np.all(np.isfinite(a), axis=1)]


def read_gps_csv(path: str | Path) -> np.ndarray:
    """(n, 3) lat, lon, alt (deg, deg, m) of a CSV with a header naming the columns (lat/latitude,
    lon/longitude, alt/altitude; any order, other columns ignored)."""
    p = Path(path)
    try:
        with p.open(newline="") as f:
            rd = csv.reader(f)
            header = [h.strip().lower() for h in next(rd, [])]
            idx = []
            for names, what in ((_LAT, "latitude"), (_LON, "longitude"), (_ALT, "altitude")):
                hit = [i for i, h in enumerate(header) if h in names]
                if not hit:
                    raise TrackError(f"{p}: header {header!r:.80} has no {what} column; allowed one of "
                                     + ", ".join(names))
                idx.append(hit[0])
            rows = []
            for k, row in enumerate(rd, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                try:
                    rows.append(tuple(float(row[i]) for i in idx))
                except (ValueError, IndexError):
                    raise TrackError(f"{p}: line {k}: {','.join(row)[:60]!r} is not allowed; allowed numbers in "
                                     "the lat, lon and alt columns") from None
    except OSError as e:
        raise TrackError(f"{p}: cannot read the GPS CSV: {e.strerror}") from None
    except UnicodeDecodeError:
        raise TrackError(f"{p}: not a text CSV; allowed a UTF-8 CSV with lat, lon, alt columns") from None
    return _checked(np.asarray(rows, dtype=float).reshape(-1, 3), p)


def _checked(a: np.ndarray, p: Path) -> np.ndarray:
    bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1) | (np.abs(a[:, 0]) > 90) | (np.abs(a[:, 1]) > 180))
    if bad.size:
        raise TrackError(f"{p}: fix {bad[0]} = {tuple(a[bad[0]].tolist())!r} is not allowed; allowed finite lat in "
                         "[-90, 90] deg, lon in [-180, 180] deg, alt in m")
    return a


def track_from_fixes(fixes: np.ndarray, name: str, closed: bool, sigma_m: float = 1.0, step_m: float = 1.0,
                     source: str = "<gps>") -> GpsTrack:
    """The smoothed track through the fixes (n, 3: lat, lon, alt); see the module docstring."""
    if not (math.isfinite(sigma_m) and sigma_m > 0):
        raise TrackError(f"{source}: sigma_m = {sigma_m!r} is not allowed; allowed > 0 m")
    if not (math.isfinite(step_m) and 0.05 <= step_m <= 10):
        raise TrackError(f"{source}: step_m = {step_m!r} is not allowed; allowed [0.05, 10] m")
    x, y = project(fixes[:, 0], fixes[:, 1])
    z = fixes[:, 2].astype(float)
    keep = np.concatenate(([True], np.hypot(np.diff(x), np.diff(y)) > 1e-3))  # a standing car repeats its fix
    x, y, z = x[keep], y[keep], z[keep]
    if closed and math.hypot(x[-1] - x[0], y[-1] - y[0]) < 1e-3:
        x, y, z = x[:-1], y[:-1], z[:-1]
    if x.size < 8:
        raise TrackError(f"{source}: {x.size} distinct fixes are not allowed; allowed at least 8")
    nfix = int(x.size)
    if closed:
        x, y, z = np.append(x, x[0]), np.append(y, y[0]), np.append(z, z[0])
    u = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    tck, _ = splprep([x, y, z], u=u, s=2.0 * x.size * sigma_m ** 2, per=1 if closed else 0, k=3)
    # stations by arc length of the smoothed line (fine evaluation, then uniform in s)
    uf = np.linspace(u[0], u[-1], max(2000, int(u[-1] / 0.1)))
    xf, yf, zf = splev(uf, tck)
    sf = np.concatenate(([0.0], np.cumsum(np.sqrt(np.diff(xf) ** 2 + np.diff(yf) ** 2 + np.diff(zf) ** 2))))
    n = max(2, int(math.ceil(sf[-1] / step_m)) + 1)
    s = np.linspace(0.0, sf[-1], n)
    us = np.interp(s, sf, uf)
    dx, dy, _ = splev(us, tck, der=1)
    ddx, ddy, _ = splev(us, tck, der=2)
    kappa = (dx * ddy - dy * ddx) / np.maximum((dx * dx + dy * dy) ** 1.5, 1e-300)
    zs = np.asarray(splev(us, tck)[2])
    if closed:
        zs[-1] = zs[0]
    # residual: each fix to the nearest point of the finely evaluated line
    d2 = (x[:, None] - xf[None, :]) ** 2 + (y[:, None] - yf[None, :]) ** 2 if x.size * xf.size <= 2e7 else None
    if d2 is None:
        resid = np.array([np.min((xi - xf) ** 2 + (yi - yf) ** 2) for xi, yi in zip(x, y)])
    else:
        resid = np.min(d2, axis=1)
    track = Track(name, s, np.asarray(kappa), zs, closed, source)
    return GpsTrack(track, float(math.sqrt(np.mean(resid))), nfix, np.column_stack([x, y]))


def import_gps_track(path: str | Path, name: str | None = None, closed: bool = True, sigma_m: float = 1.0,
                     step_m: float = 1.0, topic: str | None = None) -> GpsTrack:
    """A track from an MCAP (NavSatFix) or a CSV (lat, lon, alt) file."""
    p = Path(path)
    if p.suffix.lower() == ".csv":
        fixes = read_gps_csv(p)
    else:
        try:
            fixes = read_navsatfix_mcap(p, topic)
        except McapFormatError as e:
            raise TrackError(str(e)) from None
    return track_from_fixes(fixes, name or p.stem, closed, sigma_m, step_m, str(p))
