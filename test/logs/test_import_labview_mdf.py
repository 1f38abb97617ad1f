"""`racecar_sim import-log` of files as other tools write them (npTDMS, asammdf): LabVIEW's unset
waveform start (1904-01-01, the TDMS epoch) is relative time that --start-time places; an MDF file
with the voltage and the speed in different channel groups (rasters) is aligned onto the voltage's
raster, or refused with the real reason. Read back with an independent reader (mcap + mcap_ros2)."""

import numpy as np
import pytest

from racecar_sim_ros.cli.main import main
from racecar_sim_ros.logs.logimport import LogImportError, LogMapping, read_logger_file
from test_import_mdf import decode_all, write_mdf

LABVIEW_EPOCH = np.datetime64("1904-01-01T00:00:00", "us")  # a TDMS timestamp of zero
START_ISO = "2025-06-14T10:00:00"
START_NS = 1_749_895_200 * 10**9


def _cli(capsys, *argv):
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _labview_tdms(path, n=500, start=LABVIEW_EPOCH):
    """A DAQmx-like waveform channel (wf_increment 1 ms) whose wf_start_time LabVIEW left unset."""
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    props = {"wf_increment": 1e-3, "wf_start_offset": 0.0, "wf_start_time": start, "unit_string": "V"}
    with TdmsWriter(str(path)) as w:
        w.write_segment([RootObject({"name": "logger"}), GroupObject("Battery"),
                         ChannelObject("Battery", "PackVoltage", np.full(n, 48.0), properties=props)])
    return path


def _stamps(path, topic_part="battery"):
    out = decode_all(path)
    topic = next(k for k in out if topic_part in k)
    return np.array([log_time for log_time, _, _ in out[topic]], dtype=np.int64)


def test_tdms_with_labview_unset_start_is_relative_time(tmp_path, capsys):
    src = _labview_tdms(tmp_path / "labview.tdms")
    data = read_logger_file(src)
    assert not data.absolute_time and data.t0_ns == 0 and data.t[0] == 0.0
    assert any("1904-01-01" in n and "start time" in n for n in data.notes), data.notes
    rc, _, err = _cli(capsys, "import-log", src, "--out", tmp_path / "rel.mcap")
    assert rc == 0, err
    st = _stamps(tmp_path / "rel.mcap")
    assert st[0] == 0 and st[-1] == 499_000_000
    rc, _, err = _cli(capsys, "import-log", src, "--out", tmp_path / "abs.mcap", "--start-time", START_ISO)
    assert rc == 0, err
    st = _stamps(tmp_path / "abs.mcap")
    assert st[0] == START_NS and st[-1] == START_NS + 499_000_000


def test_a_start_before_1970_is_one_refusal_that_start_time_mends(tmp_path, capsys):
    """A set but impossible start (1960): the refusal names the start and offers --start-time, and
    --start-time then replaces it (it does not answer "already absolute")."""
    src = _labview_tdms(tmp_path / "sixties.tdms", start=np.datetime64("1960-03-01T12:00:00", "us"))
    rc, _, err = _cli(capsys, "import-log", src, "--out", tmp_path / "x.mcap")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1, err
    assert "1960-03-01T12:00:00" in lines[0] and "before 1970" in lines[0] and "--start-time" in lines[0], lines[0]
    assert "starts at 0.0 s" not in lines[0]
    rc, _, err = _cli(capsys, "import-log", src, "--out", tmp_path / "x.mcap", "--start-time", START_ISO)
    assert rc == 0, err
    assert _stamps(tmp_path / "x.mcap")[0] == START_NS


def _rasters(tmp_path, version="4.10"):
    """Voltage at 1 kHz in group 0, speed at 100 Hz in group 1 (as CANape / a DAQ records them)."""
    tu = np.arange(2000) * 1e-3
    tv = np.arange(200) * 1e-2 + 0.005
    u = 48.0 - 0.001 * np.arange(2000)
    v = 2.0 * tv
    return write_mdf(tmp_path / f"rasters_{version}.mf4", tu, {"PackVoltage": (u, "V")}, version=version,
                     extra_groups=[{"VehicleSpeed": (tv, v, "m/s")}]), tu, u, tv, v


def test_mdf_speed_in_another_raster_is_aligned_onto_the_voltage(tmp_path):
    path, tu, u, tv, v = _rasters(tmp_path)
    data = read_logger_file(path, mapping=LogMapping(voltage="PackVoltage", speed="VehicleSpeed"))
    inside = (tu >= tv[0]) & (tu <= tv[-1])  # no speed before its first / after its last sample: cut
    np.testing.assert_array_equal(data.t, tu[inside])
    np.testing.assert_array_equal(data.u, u[inside])
    np.testing.assert_allclose(data.v, 2.0 * tu[inside], rtol=0, atol=1e-12)  # linear speed: interpolation exact
    assert any("interpolated" in n and "VehicleSpeed" in n for n in data.notes), data.notes
    assert any(f"{int((~inside).sum())} voltage sample(s) outside" in n for n in data.notes), data.notes


def test_mdf_voltage_and_speed_in_groups_that_never_overlap_is_refused_with_the_reason(tmp_path):
    tu = np.arange(100) * 1e-3
    tv = 100.0 + np.arange(10) * 1e-2
    path = write_mdf(tmp_path / "apart.mf4", tu, {"PackVoltage": (np.full(100, 48.0), "V")},
                     extra_groups=[{"VehicleSpeed": (tv, np.ones(10), "m/s")}])
    with pytest.raises(LogImportError) as ei:
        read_logger_file(path, mapping=LogMapping(voltage="PackVoltage", speed="VehicleSpeed"))
    text = str(ei.value)
    assert "VehicleSpeed" in text and "group 1" in text and "never overlap" in text and "\n" not in text, text
    assert "none has a matching voltage channel" not in text


def test_mdf_rasters_import_through_the_cli(tmp_path, capsys):
    path, *_ = _rasters(tmp_path)
    rc, _, err = _cli(capsys, "import-log", path, "--out", tmp_path / "r.mcap", "--voltage-column", "PackVoltage",
                      "--speed-column", "VehicleSpeed")
    assert rc == 0, err
    out = decode_all(tmp_path / "r.mcap")
    assert any("velocity" in k for k in out), list(out)


def test_start_time_on_a_datetime_time_channel_is_refused_once(tmp_path, capsys):
    """Date-times in the time channel itself: --start-time has nothing to place (one text)."""
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    t = np.datetime64("2025-06-14T10:00:00", "us") + np.arange(100) * np.timedelta64(1000, "us")
    path = tmp_path / "dt.tdms"
    with TdmsWriter(str(path)) as w:
        w.write_segment([RootObject({}), GroupObject("Battery"), ChannelObject("Battery", "Time", t),
                         ChannelObject("Battery", "PackVoltage", np.full(100, 48.0))])
    rc, _, err = _cli(capsys, "import-log", path, "--out", tmp_path / "x.mcap", "--start-time", START_ISO)
    assert rc == 2 and "already absolute" in err and "date-times" in err, err
