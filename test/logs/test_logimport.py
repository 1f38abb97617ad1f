"""Bring your own data: CSV / NI TDMS logger files -> ROS 2 MCAP (core.logimport), the synthetic sample
log in data/ (scripts/make_sample_log.py) and measured-vs-simulated comparison (core.logcompare).

Files are made here (CSV text, npTDMS TdmsWriter); MCAPs are read back with an independent reader
(mcap's make_reader + mcap_ros2's DecoderFactory), not with the code under test. Needs the ROS
message definitions on AMENT_PREFIX_PATH (``source scripts/env.sh`` / ``bash scripts/test.sh``).
"""
import importlib.util
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from racecar_sim_ros.logs.logimport import (TOPIC_BATTERY, TOPIC_INFO, TOPIC_SAMPLES, TOPIC_VELOCITY,
                                            ImportOptions, LogImportError, LogMapping, import_log, read_log_mcap,
                                            read_logger_file)
from racecar_sim_ros.measured import estimate_noise_sigma

REPO = Path(__file__).resolve().parents[2]
SAMPLE_MCAP = REPO / "data" / "sample_voltage_log.mcap"
SAMPLE_CSV = REPO / "data" / "sample_voltage_log.csv"


def decode_all(path):
    """Independent reader: every message decoded by mcap_ros2, with channel/schema metadata and the summary."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        header = r.get_header()
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        for schema, channel, message, msg in r.iter_decoded_messages(log_time_order=True):
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, message.publish_time, msg))
    return header, meta, out


def stamp_ns(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def signals(n=3000, rate=1000.0, seed=3):
    """A launch-like battery trace: voltage (V), current (A, discharge positive), speed (m/s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    i = np.where(t > 0.5, 200.0 * np.exp(-(t - 0.5) / 2.0), 0.0) + 0.2 * rng.standard_normal(n)
    u = 48.0 - 0.07 * i + 0.02 * rng.standard_normal(n)
    v = np.where(t > 0.5, 6.0 * (t - 0.5), 0.0)
    return t, u, i, v


def write_csv(path, header, rows, comments=("# made by test_logimport",)):
    path.write_text("\n".join([*comments, header, *rows]) + "\n")
    return path


# ------------------------------------------------------------------------------------------------ CSV

def test_csv_import_with_units_and_divider_round_trips(tmp_path):
    t, u, i, v = signals()
    # logger: time in ms, the ADC input in mV behind a 1:10 divider, current in mA, wheel speed in km/h
    rows = [f"{t[k] * 1e3:.3f};{u[k] / 10 * 1e3:.4f};{i[k] * 1e3:.1f};{v[k] * 3.6:.3f}" for k in range(t.size)]
    src = write_csv(tmp_path / "run.csv", "time_ms;ai0 [mV];I (mA);wheel speed [km/h]", rows)
    out = tmp_path / "run.mcap"
    s = import_log(src, out, mapping=LogMapping(voltage="ai0", voltage_scale=10.0),
                   options=ImportOptions(speed_rate_hz=None))
    assert s.columns["time"]["unit"] == "ms" and s.columns["voltage"]["unit"] == "mV"
    assert s.columns["current"]["unit"] == "mA" and s.columns["speed"]["unit"] == "km/h"
    assert s.n_rows == s.n_written == t.size and s.rate_hz == pytest.approx(1000.0)
    assert s.duration_s == pytest.approx(t[-1]) and not s.batched
    text = s.summary()
    assert "3000 voltage samples written" in text and "1000 Hz" in text and TOPIC_BATTERY in text

    header, meta, msgs = decode_all(out)
    assert header.profile == "ros2"
    assert set(msgs) == {TOPIC_BATTERY, TOPIC_VELOCITY, TOPIC_INFO}
    bat, vel = msgs[TOPIC_BATTERY], msgs[TOPIC_VELOCITY]
    assert len(bat) == len(vel) == t.size and len(msgs[TOPIC_INFO]) == 1
    assert {m[0] for m in bat} == {"sensor_msgs/msg/BatteryState"}
    assert {m[0] for m in vel} == {"geometry_msgs/msg/TwistStamped"}
    st = np.array([stamp_ns(m[3]) for m in bat])
    assert np.array_equal(st, np.round(np.round(t * 1e3, 3) * 1e6).astype(np.int64))
    assert all(m[1] == m[2] == stamp_ns(m[3]) for m in bat + vel)  # log time = publish time = header stamp
    uu = np.array([m[3].voltage for m in bat])
    ii = np.array([m[3].current for m in bat])
    np.testing.assert_allclose(uu, u, atol=2e-3)  # 0.1 uV printed at the ADC x 10, float32
    np.testing.assert_allclose(ii, -i, atol=1e-3)  # BatteryState: negative when discharging
    assert all(m[3].present and math.isnan(m[3].temperature) and math.isnan(m[3].charge) for m in bat)
    assert bat[0][3].location == "ai0 [mV]"
    np.testing.assert_allclose([m[3].twist.linear.x for m in vel], v, atol=1e-3)
    info = json.loads(msgs[TOPIC_INFO][0][3].data)
    assert info["synthetic"] is False and info["source"] == "run.csv" and info["columns"]["voltage"]["scale"] == 10
    assert meta["racecar_sim_log_info"]["synthetic"] == "false"

    log = read_log_mcap(out)  # the reader the analysis uses agrees with the independent one
    np.testing.assert_allclose(log.t, t, atol=1e-9)
    np.testing.assert_allclose(log.u, uu, rtol=0, atol=0)
    np.testing.assert_allclose(log.i, -ii, rtol=0, atol=0)
    np.testing.assert_allclose(log.v, [m[3].twist.linear.x for m in vel], rtol=0, atol=0)


def test_csv_headerless_positional_and_speed_blocks(tmp_path):
    t, u, i, v = signals(n=1000)
    src = write_csv(tmp_path / "plain.csv", f"{t[0]:.4f},{u[0]:.4f},{i[0]:.3f},{v[0]:.4f}",
                    [f"{t[k]:.4f},{u[k]:.4f},{i[k]:.3f},{v[k]:.4f}" for k in range(1, t.size)], comments=())
    out = tmp_path / "plain.mcap"
    s = import_log(src, out)  # time, voltage, current, speed by position, SI units, speed means at 100 Hz
    assert [s.columns[r]["name"] for r in ("time", "voltage", "current", "speed")] == ["1", "2", "3", "4"]
    _, _, msgs = decode_all(out)
    assert len(msgs[TOPIC_BATTERY]) == 1000 and len(msgs[TOPIC_VELOCITY]) == 100
    vel = msgs[TOPIC_VELOCITY]
    np.testing.assert_allclose([m[3].twist.linear.x for m in vel], np.round(v, 4).reshape(100, 10).mean(axis=1),
                               atol=1e-9)
    np.testing.assert_allclose([stamp_ns(m[3]) * 1e-9 for m in vel], np.round(t, 4).reshape(100, 10).mean(axis=1),
                               atol=1e-6)


def test_csv_datetime_time_column_gives_absolute_stamps(tmp_path):
    t0 = np.datetime64("2025-06-14T10:00:00", "ns")
    rows = [f"{str(t0 + np.timedelta64(2 * k, 'ms'))},{48 - 0.001 * k:.3f}" for k in range(200)]
    src = write_csv(tmp_path / "abs.csv", "timestamp,voltage [V]", rows)
    s = import_log(src, tmp_path / "abs.mcap", mapping=LogMapping(time_unit="datetime"))
    assert s.rate_hz == pytest.approx(500.0) and s.t0_ns == int(t0.astype(np.int64))
    _, _, msgs = decode_all(tmp_path / "abs.mcap")
    st = [stamp_ns(m[3]) for m in msgs[TOPIC_BATTERY]]
    assert st[0] == int(t0.astype(np.int64)) and st[-1] - st[0] == 199 * 2_000_000
    assert all(math.isnan(m[3].current) for m in msgs[TOPIC_BATTERY])  # not logged -> NaN


def test_csv_nan_samples_error_repair_and_keep(tmp_path):
    t, u, i, v = signals(n=500)
    u = u.copy()
    u[[100, 101, 300]] = np.nan
    rows = [f"{t[k]:.3f},{'' if k == 100 else 'NaN' if np.isnan(u[k]) else f'{u[k]:.4f}'},{i[k]:.3f}"
            for k in range(t.size)]
    src = write_csv(tmp_path / "nan.csv", "t [s],U_batt [V],current [A]", rows)
    with pytest.raises(LogImportError) as e:
        import_log(src, tmp_path / "x.mcap")
    msg = str(e.value)
    assert "voltage column 'U_batt [V]'" in msg and "3 NaN/Inf" in msg and "u[100]" in msg
    assert "finite numbers" in msg and "line 3 of the file" in msg and not (tmp_path / "x.mcap").exists()

    s = import_log(src, tmp_path / "drop.mcap", options=ImportOptions(bad_samples="drop"))
    assert s.report["nan_dropped"] == 3 and s.n_written == 497 and "3 NaN/Inf" in s.summary()
    _, _, msgs = decode_all(tmp_path / "drop.mcap")
    assert len(msgs[TOPIC_BATTERY]) == 497
    assert not any(math.isnan(m[3].voltage) for m in msgs[TOPIC_BATTERY])
    st = {stamp_ns(m[3]) for m in msgs[TOPIC_BATTERY]}
    assert int(round(t[100] * 1e9)) not in st and int(round(t[99] * 1e9)) in st  # the row is gone from every field

    s = import_log(src, tmp_path / "keep.mcap", options=ImportOptions(bad_samples="keep"))
    assert s.report["nan_dropped"] == 3 and s.n_written == 500
    _, _, msgs = decode_all(tmp_path / "keep.mcap")
    uu = np.array([m[3].voltage for m in msgs[TOPIC_BATTERY]])
    assert np.array_equal(np.flatnonzero(np.isnan(uu)), [100, 101, 300])


def test_csv_decimal_comma(tmp_path):
    rows = [f"{k * 0.01:.2f};{48 - 0.01 * k:.3f}".replace(".", ",") for k in range(50)]
    src = write_csv(tmp_path / "de.csv", "Zeit [s];U [V]", rows)
    with pytest.raises(LogImportError, match=r"line 3: time column 'Zeit \[s\]' = '0,00' is not a number.*decimal"):
        import_log(src, tmp_path / "de.mcap", mapping=LogMapping(delimiter=";"))
    s = import_log(src, tmp_path / "de.mcap", mapping=LogMapping(decimal=","))
    assert s.n_written == 50
    log = read_log_mcap(tmp_path / "de.mcap")
    np.testing.assert_allclose(log.u, 48 - 0.01 * np.arange(50), atol=1e-5)


# ------------------------------------------------------------------------------------------------ TDMS

def write_tdms(path, group="Battery", channels=None, root_props=None):
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    with TdmsWriter(str(path)) as w:
        objs = [RootObject(root_props or {"name": "test"}), GroupObject(group)]
        for name, (data, props) in (channels or {}).items():
            objs.append(ChannelObject(group, name, data, properties=props))
        w.write_segment(objs)
    return path


WF0 = np.datetime64("2025-06-14T10:00:00.000000", "us")


def test_tdms_high_rate_waveform_batches_with_divider(tmp_path):
    rate, n = 5000.0, 12_345  # NI 9239 at 5 kS/s: above the 2 kHz threshold -> VoltageSamples batches
    t, u, i, v = signals(n=n, rate=rate)
    wf = {"wf_start_time": WF0, "wf_increment": 1 / rate, "wf_start_offset": 0.0}
    src = write_tdms(tmp_path / "run.tdms", channels={
        "ai0": ((u / 10.0) * 1e3, {**wf, "unit_string": "mV"}),  # 1:10 divider, logged in mV
        "I_hall": (i, {**wf, "unit_string": "A"}),
        "speed": (v * 3.6, {**wf, "unit_string": "km/h"}),
    })
    out = tmp_path / "run.mcap"
    s = import_log(src, out, mapping=LogMapping(voltage="ai0", current="I_hall", voltage_scale=10.0))
    assert s.batched and s.rate_hz == pytest.approx(rate) and s.t0_ns == int(WF0.astype("datetime64[ns]").astype(np.int64))
    assert s.columns["voltage"]["unit"] == "mV" and s.columns["time"]["source"] == "waveform properties"
    header, _, msgs = decode_all(out)
    assert header.profile == "ros2"
    batches = msgs[TOPIC_SAMPLES]
    assert len(batches) == math.ceil(n / 500) and {b[0] for b in batches} == {"racecar_sim_interfaces/msg/VoltageSamples"}
    assert [b[3].sequence for b in batches] == list(range(len(batches)))
    assert {b[3].channel for b in batches} == {"ai0"} and {b[3].unit for b in batches} == {"V"}
    assert all(b[3].sample_period == pytest.approx(2e-4, rel=1e-12) for b in batches)
    assert sum(len(b[3].samples) for b in batches) == n and len(batches[-1][3].samples) == n % 500
    t0 = s.t0_ns
    for k, b in enumerate(batches):
        assert stamp_ns(b[3]) == t0 + int(round(k * 500 / rate * 1e9)) == b[1]
    np.testing.assert_allclose(np.concatenate([b[3].samples for b in batches]), u, rtol=2e-7)
    # per-batch means of voltage and current on /racecar/battery, stamped at the batch centre
    bat = msgs[TOPIC_BATTERY]
    assert len(bat) == len(batches)
    np.testing.assert_allclose([m[3].current for m in bat[:-1]], -i[: (len(bat) - 1) * 500].reshape(-1, 500).mean(1),
                               rtol=1e-6, atol=1e-5)
    assert stamp_ns(bat[0][3]) == t0 + int(round(499 / 2 / rate * 1e9))
    vel = msgs[TOPIC_VELOCITY]
    assert len(vel) == math.ceil(n / 50)  # 100 Hz means of blocks of 50
    np.testing.assert_allclose(vel[10][3].twist.linear.x, v[500:550].mean(), rtol=1e-9, atol=1e-9)

    log = read_log_mcap(out)
    assert log.voltage_topic == TOPIC_SAMPLES and log.t0_ns == t0 and log.t.size == n
    np.testing.assert_allclose(log.t, t, atol=1e-9)
    np.testing.assert_allclose(log.u, u, rtol=2e-7)


def test_tdms_time_channel_and_repair_splits_batches(tmp_path):
    rate, n = 4000.0, 2000
    t, u, i, _ = signals(n=n, rate=rate)
    u = u.copy()
    u[777] = np.nan
    ts = WF0 + (t * 1e6).round().astype("timedelta64[us]")
    src = write_tdms(tmp_path / "tc.tdms", group="Log", channels={
        "Time": (ts, {}), "U_batt": (u, {"unit_string": "V"})})
    with pytest.raises(LogImportError, match=r"voltage channel 'U_batt' with time channel 'Time'.*1 NaN/Inf.*u\[777\]"):
        import_log(src, tmp_path / "x.mcap")
    s = import_log(src, tmp_path / "tc.mcap", options=ImportOptions(bad_samples="drop", batch_s=0.05))
    assert s.batched and s.report["nan_dropped"] == 1 and s.n_written == n - 1
    _, _, msgs = decode_all(tmp_path / "tc.mcap")
    b = msgs[TOPIC_SAMPLES]
    # 200 samples per batch; the dropped sample 777 ends a batch and the next starts at 778
    starts = [round((stamp_ns(m[3]) - s.t0_ns) * 1e-9 * rate) for m in b]
    assert starts == [0, 200, 400, 600, 778, 978, 1178, 1378, 1578, 1778, 1978]
    assert [len(m[3].samples) for m in b][3:5] == [177, 200]
    assert not np.isnan(np.concatenate([m[3].samples for m in b])).any()
    assert TOPIC_BATTERY not in msgs  # no current logged: the voltage is on battery_samples only


def test_tdms_repair_accepts_truncated_file(tmp_path):
    t, u, _, _ = signals(n=1000)
    src = write_tdms(tmp_path / "full.tdms", channels={"ai0": (u, {"wf_increment": 1e-3, "unit_string": "V"})})
    data = src.read_bytes()
    cut = tmp_path / "cut.tdms"
    cut.write_bytes(data[: len(data) - 1000])  # the logger stopped while writing the last segment
    with pytest.raises(LogImportError, match=r"cut.tdms: the TDMS file is incomplete or damaged.*repair"):
        import_log(cut, tmp_path / "x.mcap")
    s = import_log(cut, tmp_path / "cut.mcap", options=ImportOptions(bad_samples="drop"))
    assert 0 < s.n_written < 1000 and any("incomplete" in n for n in s.notes)
    np.testing.assert_allclose(read_log_mcap(tmp_path / "cut.mcap").u, u[: s.n_written], rtol=1e-6)


# ------------------------------------------------------------------------------------------------ bad input

GOOD = [f"{k * 0.001:.3f},{48 - k * 0.001:.3f},{10 + k:.1f}" for k in range(20)]


@pytest.mark.parametrize("header,rows,mapping,expect", [
    # missing / wrong columns: the columns found are listed
    ("time,pressure,current", GOOD, None,
     r"no voltage column: columns found: 'time', 'pressure', 'current'; expected one named like"),
    ("time,U,current", GOOD, dict(voltage="ai3"),
     r"voltage column 'ai3' not found; columns found: 'time', 'U', 'current'"),
    ("stamp,U,current", GOOD, None, r"no time column: columns found: 'stamp', 'U', 'current'"),
    ("time,U,U_batt", GOOD, None, r"columns 'U', 'U_batt' could each be the voltage"),
    ("time,U,I", GOOD, dict(speed="9"), r"speed column '9' not found"),
    # units
    ("time,U,current", GOOD, dict(voltage_unit="kV"), r"unknown voltage unit 'kV'; allowed: V, mV"),
    ("time [min],U,current", GOOD, None, r"time column 'time \[min\]' declares unit 'min', which is not a time unit; "
                                         r"allowed: s, ms, us, ns, datetime"),
    ("time,U [mV],current", GOOD, dict(voltage_unit="V"),
     r"voltage 'U \[mV\]' declares unit 'mV' but 'V' was given"),
    ("time,U,current", GOOD, dict(speed_unit="knots"), r"unknown speed unit 'knots'; allowed: m/s, km/h, mph"),
    # cells
    ("time,U,current", GOOD[:5] + ["0.005,48.1O,15"] + GOOD[6:], None,
     r"line 8: voltage column 'U' = '48.1O' is not a number; expected a number in V"),
    ("time,U,current", GOOD[:5] + ["0.005"] + GOOD[6:], None,
     r"line 8: 1 cell\(s\), but the voltage 'U', current 'current' column\(s\) need at least 3"),
    ("time,U,current", GOOD[:5] + ["2025-06-14T10:00:00,48,1"] + GOOD[6:], None,
     r"line 8: time column 'time' = '2025-06-14T10:00:00' is not a number.*time unit 'datetime'"),
    ("timestamp,U", [f"2025-06-14T10:00:0{k}.5x,48" for k in range(3)], dict(time_unit="datetime"),
     r"line 3: time column 'timestamp' = '2025-06-14T10:00:00.5x' is not an ISO 8601 date-time"),
    # time order
    ("time,U,current", GOOD[:10] + ["0.0085,47.99,19"] + GOOD[11:], None,
     r"line 13: time column 'time' goes backwards: t\[10\] = 0.0085 s after t\[9\] = 0.009 s \(line 12\); "
     r"expected strictly increasing time"),
    ("time,U,current", GOOD[:10] + [GOOD[9]] + GOOD[11:], None,
     r"line 13: time column 'time' repeats: t\[10\] = 0.009 s"),
    # values
    ("time,U,current", GOOD[:3] + ["0.003,-104.9,13"] + GOOD[4:], None,
     r"voltage column 'U' with time column 'time'.*1 value\(s\) out of range, first u\[3\] = -104.9 V; allowed: \[0, 100\] V"),
    ("time,U,current", GOOD[:3] + ["0.003,47.9,"] + GOOD[4:], None,
     r"line 6: current column 'current' = nan; expected a number"),
])
def test_bad_csv_names_the_column_and_what_was_expected(tmp_path, header, rows, mapping, expect):
    src = write_csv(tmp_path / "bad.csv", header, rows)
    with pytest.raises(LogImportError) as e:  # the mapping itself may be refused (a unit it does not know)
        import_log(src, tmp_path / "bad.mcap", mapping=LogMapping(**(mapping or {})))
    assert not (tmp_path / "bad.mcap").exists()
    msg = str(e.value)
    assert __import__("re").search(expect, msg), msg


def test_bad_files(tmp_path):
    with pytest.raises(LogImportError, match=r"nothere.csv: no such file"):
        import_log(tmp_path / "nothere.csv", tmp_path / "x.mcap")
    (tmp_path / "empty.csv").write_text("# nothing\n\n")
    with pytest.raises(LogImportError, match=r"empty.csv: no data"):
        import_log(tmp_path / "empty.csv", tmp_path / "x.mcap")
    (tmp_path / "head.csv").write_text("time,U\n")
    with pytest.raises(LogImportError, match=r"header only, no data rows \(columns found: \['time', 'U'\]\)"):
        import_log(tmp_path / "head.csv", tmp_path / "x.mcap")
    (tmp_path / "log.bin").write_bytes(b"\x00\x01")
    with pytest.raises(LogImportError, match=r"cannot tell the format from the extension '.bin'"):
        import_log(tmp_path / "log.bin", tmp_path / "x.mcap")
    with pytest.raises(LogImportError, match=r"format 'xlsx' unknown; allowed: csv, tdms"):
        import_log(tmp_path / "head.csv", tmp_path / "x.mcap", fmt="xlsx")
    with pytest.raises(LogImportError, match=r"voltage_scale = -10: must be a finite number > 0"):
        LogMapping(voltage_scale=-10)
    with pytest.raises(LogImportError, match=r"bad_samples = 'ignore'; allowed: error, drop, keep"):
        ImportOptions(bad_samples="ignore")
    # a relative log starting before 0 cannot be stamped without a start time
    src = write_csv(tmp_path / "neg.csv", "time,U", [f"{-1 + 0.01 * k:.2f},48" for k in range(10)])
    with pytest.raises(LogImportError, match=r"time column 'time' starts at -1.0 s: a ROS stamp cannot be negative"):
        import_log(src, tmp_path / "x.mcap")
    s = import_log(src, tmp_path / "neg.mcap", start_time="2025-06-14T10:00:00")
    assert s.t0_ns == int(np.datetime64("2025-06-14T10:00:00", "ns").astype(np.int64))


def test_log_info_records_the_voltage_range_and_the_time_outliers(tmp_path):
    from racecar_sim_ros.measured import U_MAX_V, U_MIN_V

    t = np.arange(100) * 1e-3
    t[40] = 1e300  # one corrupt time stamp
    src = write_csv(tmp_path / "o.csv", "time,U", [f"{x!r},48.0" for x in t.tolist()])
    s = import_log(src, tmp_path / "o.mcap", options=ImportOptions(bad_samples="drop"))
    assert s.time_outliers == 1 and s.n_written == 99 and s.report["out_of_order_dropped"] == 0
    _, meta, msgs = decode_all(tmp_path / "o.mcap")
    info = json.loads(msgs[TOPIC_INFO][0][3].data)
    assert info["u_range_v"] == [U_MIN_V, U_MAX_V] and info["voltage_validation"]["time_outliers"] == 1
    assert json.loads(meta["racecar_sim_log_info"]["json"]) == info


def test_bad_tdms(tmp_path):
    (tmp_path / "junk.tdms").write_bytes(b"this is not a TDMS file at all" * 20)
    with pytest.raises(LogImportError, match=r"junk.tdms: not a readable TDMS file \(ValueError: Segment does not start "
                                             r"with b'TDSm'.*expected an NI TDMS file"):
        import_log(tmp_path / "junk.tdms", tmp_path / "x.mcap")
    (tmp_path / "stub.tdms").write_bytes(b"TDSm\x0e\x00\x00\x00")
    with pytest.raises(LogImportError, match=r"stub.tdms: the TDMS file has no groups \(empty or truncated file\); expected a group with a voltage channel"):
        import_log(tmp_path / "stub.tdms", tmp_path / "x.mcap")
    wf = {"wf_increment": 1e-3}
    u = np.full(100, 48.0)
    src = write_tdms(tmp_path / "g.tdms", group="Battery", channels={"ai0": (u, wf), "ai1": (u, wf)})
    with pytest.raises(LogImportError, match=r"TDMS group 'Logger' not found; groups present: 'Battery'"):
        import_log(src, tmp_path / "x.mcap", mapping=LogMapping(tdms_group="Logger", voltage="ai0"))
    with pytest.raises(LogImportError, match=r"TDMS group 'Battery': voltage channel 'ai7' not found; "
                                             r"channels found: 'ai0', 'ai1'"):
        import_log(src, tmp_path / "x.mcap", mapping=LogMapping(voltage="ai7"))
    with pytest.raises(LogImportError, match=r"TDMS group 'Battery': no voltage channel: channels found: 'ai0', 'ai1'"):
        import_log(src, tmp_path / "x.mcap")
    src = write_tdms(tmp_path / "nt.tdms", channels={"ai0": (u, {"unit_string": "V"})})
    with pytest.raises(LogImportError, match=r"voltage channel 'ai0' has no time: no wf_increment property and no "
                                             r"time channel \(properties present: unit_string"):
        import_log(src, tmp_path / "x.mcap")
    src = write_tdms(tmp_path / "un.tdms", channels={"ai0": (u, {**wf, "unit_string": "Pa"})})
    with pytest.raises(LogImportError, match=r"voltage channel 'ai0' has unit_string 'Pa', not a voltage unit \(V, mV\)"):
        import_log(src, tmp_path / "x.mcap")
    src = write_tdms(tmp_path / "s.tdms", channels={"ai0": (u, wf), "note": (np.array(["a"] * 100), {})})
    with pytest.raises(LogImportError, match=r"current channel 'note' holds .* data; expected numbers"):
        import_log(src, tmp_path / "x.mcap", mapping=LogMapping(voltage="ai0", current="note"))
    src = write_tdms(tmp_path / "len.tdms", channels={"ai0": (u, wf), "current": (np.ones(60), {})})
    with pytest.raises(LogImportError, match=r"channels have different lengths \(voltage 'ai0': 100, current "
                                             r"'current': 60\); expected one sample per channel at a common rate"):
        import_log(src, tmp_path / "x.mcap")
    t = np.arange(100) * 1e-3
    t[50] = t[48]
    src = write_tdms(tmp_path / "nm.tdms", channels={"t": (t, {"unit_string": "s"}), "U": (u, {})})
    with pytest.raises(LogImportError, match=r"sample 50: time channel 't' goes backwards: t\[50\] = 0.048 s after "
                                             r"t\[49\] = 0.049 s"):
        import_log(src, tmp_path / "x.mcap")


def test_read_log_mcap_refuses_a_file_without_voltage(tmp_path):
    from racecar_sim_ros.logs.mcap_io import McapFormatError, McapRecorder, ros2_schema_text  # noqa: F401
    from mcap_ros2.writer import Writer

    p = tmp_path / "other.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        sch = w.register_msgdef("std_msgs/msg/String", ros2_schema_text("std_msgs/msg/String"))
        w.write_message("/chatter", sch, {"data": "hi"}, log_time=1)
        w.finish()
    with pytest.raises(McapFormatError, match=r"no measured voltage: neither /racecar/battery .* topics present: "
                                              r"/chatter \(std_msgs/msg/String\)"):
        read_log_mcap(p)


# ------------------------------------------------------------------------------------------------ sample log

def _generator():
    spec = importlib.util.spec_from_file_location("make_sample_log", REPO / "scripts" / "make_sample_log.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_sample_log_is_labelled_synthetic_and_matches_its_generator(tmp_path):
    gen = _generator()
    assert SAMPLE_MCAP.stat().st_size < 2e6 and SAMPLE_CSV.stat().st_size < 2e6
    header, meta, msgs = decode_all(SAMPLE_MCAP)
    assert header.profile == "ros2"
    info = json.loads(msgs[TOPIC_INFO][0][3].data)
    assert info["synthetic"] is True and "SYNTHETIC" in info["description"]
    assert meta["racecar_sim_log_info"]["synthetic"] == "true"
    assert SAMPLE_CSV.read_text().startswith("# SYNTHETIC")
    truth = info["truth"]
    bat = msgs[TOPIC_BATTERY]
    n = int(round(gen.TOTAL_S * gen.FS_HZ)) - int(round(gen.GAP_S * gen.FS_HZ))
    assert len(bat) == n and len(msgs[TOPIC_VELOCITY]) == n // 10
    u = np.array([m[3].voltage for m in bat])
    t = np.array([stamp_ns(m[3]) for m in bat]) * 1e-9
    # faults as documented: NaN samples and the overrun, spikes to the ADC rail x divider, a 40 ms gap
    assert np.isnan(u).sum() == len(truth["faults"]["nan_at_s"]) + truth["faults"]["overrun_samples"]
    assert np.sum(u < -100) == len(truth["faults"]["spikes_at_s"])
    np.testing.assert_allclose(u[u < -100], -105.2, atol=1e-3)
    assert np.max(np.diff(t)) == pytest.approx(0.041, abs=1e-6)
    # the logger model: gain/offset error at rest, white noise of ~35 mV, a sag of a few volts at the finish
    rest = (t < truth["launch_at_s"] - 0.01) & np.isfinite(u) & (u > 0)
    expect = truth["U_ocv_V"] / (1 + truth["voltage_channel"]["gain_error_rel"]) + 10 * truth["voltage_channel"]["adc_offset_V"]
    assert np.mean(u[rest]) == pytest.approx(expect, abs=0.01)
    assert estimate_noise_sigma(u[rest]) == pytest.approx(truth["voltage_channel"]["noise_V_rms"], rel=0.15)
    assert 2.0 < truth["sag"]["at_finish_V"] < 4.0
    end = (t > 13.5) & np.isfinite(u)
    assert truth["U_ocv_V"] - np.mean(u[end]) > 1.5  # not recovered: state of charge
    # regenerate in a temp dir: the same files (byte for byte on this machine; decoded samples in any case)
    g = gen.generate(tmp_path)
    fresh = read_log_mcap(g["mcap"])
    committed = read_log_mcap(SAMPLE_MCAP)
    assert np.array_equal(np.isnan(fresh.u), np.isnan(committed.u))
    np.testing.assert_allclose(fresh.t, committed.t, atol=1e-9)
    np.testing.assert_allclose(fresh.u, committed.u, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(fresh.i, committed.i, atol=0.011, equal_nan=True)
    np.testing.assert_allclose(fresh.v, committed.v, atol=1e-3)
    print("sample CSV identical:", g["csv"].read_bytes() == SAMPLE_CSV.read_bytes(),
          "MCAP identical:", g["mcap"].read_bytes() == SAMPLE_MCAP.read_bytes())


def test_committed_sample_csv_imports_to_the_committed_mcap_samples(tmp_path):
    s = import_log(SAMPLE_CSV, tmp_path / "csv.mcap", mapping=LogMapping(voltage="ai0", voltage_scale=10.0),
                   options=ImportOptions(bad_samples="drop"))
    assert s.report["nan_dropped"] == 8 and s.report["out_of_range_dropped"] == 5 and len(s.report["gaps"]) == 1
    a, b = read_log_mcap(tmp_path / "csv.mcap"), read_log_mcap(SAMPLE_MCAP)
    ok = np.isfinite(b.u) & (b.u > 0)
    np.testing.assert_array_equal(a.u, b.u[ok])
    np.testing.assert_array_equal(a.t, b.t[ok])


# ------------------------------------------------------------------------------------------------ compare

def test_compare_log_command_writes_png_and_numbers(tmp_path, capsys):
    from racecar_sim_ros.cli.main import main

    out = tmp_path / "cmp"
    rc = main(["compare-log", str(SAMPLE_MCAP), "--supply", "measured", "--calibrate", "--quiet", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    png = out / "compare.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    d = json.loads((out / "compare.json").read_text())
    truth = read_log_mcap(SAMPLE_MCAP).info["truth"]
    assert d["synthetic"] is True and d["supply"] == "measured"
    assert d["t_launch_s"] == pytest.approx(truth["launch_at_s"], abs=2e-3)
    assert d["window_s"] == pytest.approx(truth["event_time_s"], abs=2e-3)
    # driven by the measured voltage, the model reproduces the logged run to the sensor noise
    e = d["errors"]
    assert e["speed"]["rms"] < 0.06 and abs(e["speed"]["mean"]) < 0.02 and e["speed"]["n"] > 900
    assert e["current"]["rms"] < 3.0 and abs(e["current"]["mean"] - truth["current_sensor"]["offset_A"]) < 0.2
    assert e["voltage"]["rms"] < 0.2
    cal = d["calibration"]
    assert set(cal["values"]) == {"I_max"} and cal["values"]["I_max"] == pytest.approx(truth["I_max_A"], rel=0.01)
    assert "speed" in text and "RMS" in text and "I_max = " in text and str(png) in text


def test_compare_log_battery_model_shows_the_sag_and_calibration_absorbs_it(tmp_path):
    from racecar_sim_ros.analysis.logcompare import compare_log
    from racecar_sim_ros.plots.logcompare import write_comparison

    cmp = compare_log(SAMPLE_MCAP, calibrate=True, calibrate_grid=5)
    truth = cmp.log.info["truth"]
    # the Thevenin battery alone does not sag: the model is too fast and its voltage too high
    assert cmp.errors["speed"].rms > 0.2 and cmp.errors["speed"].mean < 0
    assert cmp.errors["voltage"].mean < -1.0
    # fitting R_batt to the speed trace absorbs the sag into a larger internal resistance
    assert cmp.calibration.values["R_batt"] > truth["R_batt_ohm"] * 1.1
    assert cmp.errors_cal["speed"].rms < 0.5 * cmp.errors["speed"].rms
    paths = write_comparison(cmp, tmp_path)
    assert paths["png"].is_file() and json.loads(paths["json"].read_text())["calibration"]["values"]["R_batt"] > 0


def test_compare_log_refuses_what_it_cannot_compare(tmp_path):
    from racecar_sim_ros.analysis.logcompare import LogCompareError, compare_log

    src = write_csv(tmp_path / "u.csv", "time,U", [f"{k * 0.001:.3f},48" for k in range(100)])
    import_log(src, tmp_path / "u.mcap")
    with pytest.raises(LogCompareError, match=r"neither a speed \(/racecar/measured/velocity\) nor a current"):
        compare_log(tmp_path / "u.mcap")
    with pytest.raises(LogCompareError, match=r"fit R_batt with supply 'measured'"):
        compare_log(SAMPLE_MCAP, supply="measured", calibrate=True, fit=("R_batt",))
    with pytest.raises(LogCompareError, match=r"supply 'battery' unknown; allowed: model, measured"):
        compare_log(SAMPLE_MCAP, supply="battery")


def test_import_log_command(tmp_path, capsys):
    from racecar_sim_ros.cli.main import main

    out = tmp_path / "s.mcap"
    rc = main(["import-log", str(SAMPLE_CSV), "--out", str(out), "--voltage-column", "ai0", "--voltage-scale", "10",
               "--repair", "--json", str(tmp_path / "s.json")])
    text = capsys.readouterr().out
    assert rc == 0
    assert "13960 in the file, 13947 voltage samples written, 1000 Hz, 14 s" in text
    assert "8 NaN/Inf; 5 out of range; 1 gap(s)" in text and "dropped" in text
    assert f"{TOPIC_BATTERY} sensor_msgs/msg/BatteryState x 13947" in text and TOPIC_VELOCITY in text
    assert json.loads((tmp_path / "s.json").read_text())["n_written"] == 13947
    rc = main(["import-log", str(SAMPLE_CSV), "--out", str(tmp_path / "y.mcap"), "--voltage-scale", "10"])
    err = capsys.readouterr().err
    assert rc == 2 and "no voltage column: columns found: 'time [s]', 'ai0 [V]', 'current [A]'" in err
    assert "--voltage-column" in err and not (tmp_path / "y.mcap").exists()
    rc = main(["import-log", str(SAMPLE_CSV), "--out", str(tmp_path / "y.mcap"), "--tdms-voltage-channel", "ai0",
               "--format", "tdms"])
    assert rc == 2 and "not a readable TDMS file" in capsys.readouterr().err


# (that logimport and logcompare import no ROS is checked for every numerical module by test_layers.py)


def test_imported_cdr_deserializes_with_rclpy_types(tmp_path):
    """The bytes the importer writes are valid CDR for rclpy's own types (the replay sends them as they are)."""
    from conftest import require_rclpy

    require_rclpy()
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from racecar_sim_interfaces.msg import VoltageSamples
    from sensor_msgs.msg import BatteryState

    from racecar_sim_ros.logs.mcap_io import read_messages

    rate, n = 5000.0, 1200
    t, u, i, v = signals(n=n, rate=rate)
    wf = {"wf_increment": 1 / rate, "wf_start_time": WF0}
    src = write_tdms(tmp_path / "r.tdms", channels={"U": (u, wf), "current": (i, wf), "speed": (v, wf)})
    import_log(src, tmp_path / "r.mcap")
    types = {TOPIC_SAMPLES: VoltageSamples, TOPIC_BATTERY: BatteryState, TOPIC_VELOCITY: TwistStamped}
    got = {}
    for m in read_messages(tmp_path / "r.mcap", list(types)):
        msg = deserialize_message(m.data, types[m.topic])
        # rclpy's own serialization has the same layout (alignment, lengths); only padding bytes may differ
        # (Fast-CDR leaves them uninitialised, mcap_ros2 writes zeros)
        assert len(serialize_message(msg)) == len(m.data)
        got.setdefault(m.topic, []).append(msg)
    assert len(got[TOPIC_SAMPLES]) == 3 and len(got[TOPIC_BATTERY]) == 3 and len(got[TOPIC_VELOCITY]) == 24
    np.testing.assert_allclose(np.concatenate([np.asarray(s.samples) for s in got[TOPIC_SAMPLES]]), u, rtol=2e-7)
    assert got[TOPIC_BATTERY][0].current == pytest.approx(-i[:500].mean(), rel=1e-6)
    # a per-sample log too (1 kHz: BatteryState per sample, current negative when discharging)
    src = write_csv(tmp_path / "r.csv", "time,voltage,current",
                    [f"{k / 1000:.3f},{u[k]:.4f},{i[k]:.3f}" for k in range(200)])
    import_log(src, tmp_path / "c.mcap")
    bs = [deserialize_message(m.data, BatteryState) for m in read_messages(tmp_path / "c.mcap", [TOPIC_BATTERY])]
    assert len(bs) == 200 and bs[150].present and bs[150].current == pytest.approx(-round(i[150], 3), abs=1e-4)
    assert bs[150].header.stamp.sec == 0 and bs[150].header.stamp.nanosec == 150_000_000


def test_import_and_read_back_report_progress_for_every_message(tmp_path):
    """import-log's and compare-log's progress lines are fed per block of messages: the counts add
    up to the messages written (read by the independent reader) and read."""
    from racecar_sim_ros.logs.logimport.log_mcap import PROGRESS_MESSAGES

    n = 2 * PROGRESS_MESSAGES + 123
    t, u, i, v = signals(n=n, rate=1000.0)
    csv = write_csv(tmp_path / "long.csv", "t [s],U [V],I [A],v [m/s]",
                    [f"{a:.3f},{b:.5f},{c:.4f},{d:.4f}" for a, b, c, d in zip(t, u, i, v)])
    wrote, read = [], []
    s = import_log(csv, tmp_path / "long.mcap", progress=wrote.append)
    _, _, topics = decode_all(tmp_path / "long.mcap")
    total = sum(len(m) for m in topics.values())
    assert sum(wrote) == total == sum(d["count"] for d in s.topics.values())
    assert wrote[:2] == [PROGRESS_MESSAGES] * 2 and len(wrote) == total // PROGRESS_MESSAGES + 1
    log = read_log_mcap(tmp_path / "long.mcap", progress=read.append)
    assert sum(read) == total and read[0] == PROGRESS_MESSAGES and log.t.size == n
