"""Tracks (model/track.py) and their import from GPS traces (logs/gps_track.py, issue 28).

The shipped tracks load and close; every bad track file is refused in one line naming the file,
the key, the value and what is allowed; a GPS trace of a known circle written as real NavSatFix
messages into an MCAP (mcap_ros2's writer) and as a CSV comes back with the circle's length and
curvature and a residual of the noise put in.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from racecar_sim_ros.logs.gps_track import import_gps_track, project
from racecar_sim_ros.model.track import TrackError, load_track, shipped_tracks, track_from_dict, track_to_dict


def test_the_shipped_tracks_load_and_closed_ones_end_where_they_start():
    assert {"oval", "slalom", "hilly", "eco_loop"} <= set(shipped_tracks())
    for name in shipped_tracks():
        t = load_track(name)
        x, y, h = t.plan()
        if t.closed:
            assert math.hypot(x[-1], y[-1]) < 1e-6 * t.length
            assert h[-1] == pytest.approx(2 * math.pi, abs=1e-9)
            assert t.elevation[-1] == pytest.approx(t.elevation[0], abs=1e-9)
    oval = load_track("oval")
    assert oval.length == pytest.approx(200 + 2 * math.pi * 25, rel=1e-12)
    assert np.max(np.abs(oval.curvature)) == pytest.approx(1 / 25)
    eco = load_track("eco_loop")
    assert np.max(eco.elevation) == pytest.approx(8.0)


def test_a_track_reads_back_from_its_stations_form():
    t = load_track("hilly")
    back = track_from_dict(yaml.safe_load(yaml.safe_dump(track_to_dict(t))), "back")
    np.testing.assert_allclose(back.s, t.s, atol=1e-4)
    np.testing.assert_allclose(back.curvature, t.curvature, atol=1e-6)
    np.testing.assert_allclose(back.elevation, t.elevation, atol=1e-4)


BAD = [
    ({"segments": [{"straight_m": -5}]}, "segments[0].straight_m = -5", "> 0 m"),
    ({"segments": [{"arc_radius_m": 0.2, "angle_deg": 90}]}, "segments[0].arc_radius_m = 0.2", ">= 1 m"),
    ({"segments": [{"arc_radius_m": 10}]}, "segments[0]", "both arc_radius_m and angle_deg"),
    ({"segments": [{"straight_m": 10, "bank_deg": 3}]}, "unknown key 'bank_deg'", "straight_m"),
    ({"segments": [{"straight_m": 10, "rise_m": 9}]}, "segments[0].rise_m = 9", "0.5 x the segment"),
    ({"segments": [{"straight_m": 10}], "closed": True}, "closed = true but the line ends 10 m", "within"),
    ({"segments": [{"straight_m": 10}], "closed": "yes"}, "closed = 'yes'", "true or false"),
    ({"stations": {"s_m": [0, 1, 1], "curvature_per_m": [0, 0, 0], "elevation_m": [0, 0, 0]}},
     "stations.s_m[2] = 1.0", "strictly increasing"),
    ({"stations": {"s_m": [0, 1], "curvature_per_m": [0, 3], "elevation_m": [0, 0]}},
     "stations.curvature_per_m[1] = 3.0", "|curvature| <= 1"),
    ({"stations": {"s_m": [0, 1], "curvature_per_m": [0, 0]}}, "stations", "s_m, curvature_per_m, elevation_m"),
    ({"stations": {"s_m": [0, 1], "curvature_per_m": [0, 0], "elevation_m": [0, ".nan"]}},
     "stations.elevation_m", "list of at least 2 numbers"),
    ({"segments": [], "stations": {}}, "both given", "exactly one"),
    ({"turns": 3}, "unknown key 'turns'", "segments"),
]


@pytest.mark.parametrize("data, names, allowed", BAD)
def test_a_bad_track_file_is_refused_in_one_line_naming_file_key_value_and_allowed(tmp_path, data, names, allowed):
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(TrackError) as e:
        load_track(f)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(f)) and names in msg and allowed in msg and "allowed" in msg


def test_an_unknown_track_name_lists_the_shipped_ones():
    with pytest.raises(TrackError, match="no shipped track of that name; allowed a YAML path or one of eco_loop"):
        load_track("nurburgring")


def _circle_fixes(R=40.0, n=400, sigma=0.3, climb=0.0, seed=1):
    """lat, lon, alt of a noisy GPS trace once round a circle of radius R (m) near Budapest."""
    rng = np.random.default_rng(seed)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    x = R * np.cos(a) + rng.normal(0, sigma, n)
    y = R * np.sin(a) + rng.normal(0, sigma, n)
    lat0, lon0 = 47.4979, 19.0402
    # invert the tangent-plane projection of a point at the centre (first order is enough here)
    m_per_deg_lat = 111132.954 - 559.822 * math.cos(2 * math.radians(lat0))
    m_per_deg_lon = 111412.84 * math.cos(math.radians(lat0))
    alt = 120.0 + climb * np.sin(a)
    return np.column_stack([lat0 + y / m_per_deg_lat, lon0 + x / m_per_deg_lon, alt])


def _write_navsatfix_mcap(path, fixes):
    from mcap_ros2.writer import Writer

    schema = ("std_msgs/Header header\nNavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\n"
              "float64[9] position_covariance\nuint8 position_covariance_type\n"
              "================================================================================\n"
              "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
              "================================================================================\n"
              "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
              "================================================================================\n"
              "MSG: sensor_msgs/NavSatStatus\nint8 status\nuint16 service\n")
    with open(path, "wb") as f:
        w = Writer(f)
        sch = w.register_msgdef("sensor_msgs/msg/NavSatFix", schema)
        for i, (la, lo, al) in enumerate(fixes):
            msg = {"header": {"stamp": {"sec": i, "nanosec": 0}, "frame_id": "gps"},
                   "status": {"status": 0, "service": 1}, "latitude": la, "longitude": lo, "altitude": al,
                   "position_covariance": [0.0] * 9, "position_covariance_type": 0}
            w.write_message("/fix", sch, msg, log_time=i * 10**8, publish_time=i * 10**8)
        # a fix without a position: left out
        w.write_message("/fix", sch, {"header": {"stamp": {"sec": 999, "nanosec": 0}, "frame_id": "gps"},
                                      "status": {"status": -1, "service": 1}, "latitude": 0.0, "longitude": 0.0,
                                      "altitude": 0.0, "position_covariance": [0.0] * 9,
                                      "position_covariance_type": 0}, log_time=10**12, publish_time=10**12)
        w.finish()


def test_a_navsatfix_mcap_of_a_circle_imports_with_its_length_curvature_and_the_noise_as_residual(tmp_path):
    R, sigma = 40.0, 0.3
    f = tmp_path / "gps.mcap"
    _write_navsatfix_mcap(f, _circle_fixes(R, sigma=sigma))
    g = import_gps_track(f, sigma_m=sigma)
    t = g.track
    assert g.fixes == 400 and t.closed
    assert t.length == pytest.approx(2 * math.pi * R, rel=0.01)
    inner = t.curvature[5:-5]
    assert np.median(inner) == pytest.approx(1 / R, rel=0.02)
    assert 0.3 * sigma < g.residual_m < 2 * sigma
    x, y, h = t.plan()
    assert abs(h[-1]) == pytest.approx(2 * math.pi, rel=0.02)


def test_a_csv_trace_imports_with_its_climb(tmp_path):
    fixes = _circle_fixes(30.0, sigma=0.2, climb=2.0)
    f = tmp_path / "gps.csv"
    f.write_text("time,Latitude,Longitude,Altitude\n" + "".join(f"{i},{a:.9f},{b:.9f},{c:.3f}\n"
                                                                 for i, (a, b, c) in enumerate(fixes)))
    t = import_gps_track(f, sigma_m=0.2).track
    assert t.length == pytest.approx(2 * math.pi * 30, rel=0.01)
    assert np.ptp(t.elevation) == pytest.approx(4.0, rel=0.05)
    assert t.elevation[-1] == t.elevation[0]


def test_a_bad_gps_csv_is_refused_in_one_line(tmp_path):
    f = tmp_path / "gps.csv"
    f.write_text("lat,lon\n47.1,19.0\n")
    with pytest.raises(TrackError, match=r"gps.csv: header \['lat', 'lon'\] has no altitude column; allowed one of alt"):
        import_gps_track(f)
    f.write_text("lat,lon,alt\n47.1,19.0,x\n")
    with pytest.raises(TrackError, match=r"gps.csv: line 2: '47.1,19.0,x' is not allowed; allowed numbers"):
        import_gps_track(f)
    f.write_text("lat,lon,alt\n" + "".join(f"{91 + i},19.0,100\n" for i in range(10)))
    with pytest.raises(TrackError, match=r"fix 0 = \(91.0, 19.0, 100.0\) is not allowed; allowed finite lat in \[-90"):
        import_gps_track(f)


def test_the_projection_keeps_distances_on_the_ellipsoid():
    # 0.001 deg of latitude at 47.5 deg N is 111.19 m on WGS84 (meridian arc), of longitude 75.3 m
    x, y = project(np.array([47.4995, 47.5005]), np.array([19.0, 19.0]))
    assert y[1] - y[0] == pytest.approx(111.19, abs=0.02)
    x, y = project(np.array([47.5, 47.5]), np.array([18.9995, 19.0005]))
    assert x[1] - x[0] == pytest.approx(75.34, abs=0.05)
