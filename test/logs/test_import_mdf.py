"""`racecar_sim import-log` of ASAM MDF files (MDF4 .mf4, MDF3 .mdf) written here by asammdf: the
same mapping options and errors as CSV and TDMS, and an MDF file imports to the same MCAP content
as the equivalent CSV (read back with an independent reader: mcap + mcap_ros2)."""
import datetime as dt

import numpy as np
import pytest

from racecar_sim_ros.logs.logimport import LogImportError, LogMapping, import_log, read_logger_file

START = dt.datetime(2025, 6, 14, 10, 0, 0, tzinfo=dt.timezone.utc)
START_ISO = "2025-06-14T10:00:00"


def _signals(n, rate, seed=7):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    i = np.where(t > 0.2, 150.0 * np.exp(-(t - 0.2) / 1.5), 0.0) + 0.2 * rng.standard_normal(n)
    u = 48.0 - 0.07 * i + 0.02 * rng.standard_normal(n)
    v = np.where(t > 0.2, 5.0 * (t - 0.2), 0.0)
    return t, u, i, v


def write_mdf(path, t, channels, version="4.10", start=START, extra_groups=()):
    """An MDF file: one group ('Logger') with ``channels`` = {name: (samples, unit)} on master ``t``."""
    from asammdf import MDF, Signal

    mdf = MDF(version=version)
    mdf.header.start_time = start
    mdf.append([Signal(np.asarray(x), t, name=name, unit=unit) for name, (x, unit) in channels.items()],
               acq_name="Logger")
    for g in extra_groups:
        mdf.append([Signal(np.asarray(x), gt, name=name, unit=unit) for name, (gt, x, unit) in g.items()])
    out = mdf.save(path, overwrite=True)
    mdf.close()
    return out


def write_equivalent_csv(path, t, columns):
    """The same numbers as a CSV (full float precision): the channel names as the header (the units
    then come from the mapping), relative time."""
    names = ["time"] + list(columns)
    rows = [",".join(repr(float(x)) for x in (t[k], *(c[k] for c, _ in columns.values()))) for k in range(t.size)]
    path.write_text("\n".join([",".join(names), *rows]) + "\n")
    return path


def decode_all(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as f:
        for _, channel, message, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, _fields(msg)))
    return out


def _fields(msg):
    """A decoded message as nested plain data (NaN as a string, so that equal NaNs compare equal)."""
    if hasattr(msg, "__slots__"):
        return {k: _fields(getattr(msg, k)) for k in msg.__slots__}
    if isinstance(msg, (list, tuple)):
        return [_fields(x) for x in msg]
    if isinstance(msg, float) and msg != msg:
        return "nan"
    return msg


@pytest.mark.parametrize("version, suffix, rate", [("4.10", "mf4", 1000.0), ("3.30", "mdf", 1000.0),
                                                   ("4.10", "mf4", 5000.0)])
def test_mdf_imports_to_the_same_mcap_content_as_the_equivalent_csv(tmp_path, version, suffix, rate):
    n = 3000
    t, u, i, v = _signals(n, rate)
    cols = {"U_batt": (u / 10.0 * 1e3, "mV"), "I_batt": (i, "A"), "wheel_speed": (v * 3.6, "km/h")}
    mdf = write_mdf(tmp_path / f"run.{suffix}", t, cols, version=version)
    csv = write_equivalent_csv(tmp_path / "run.csv", t, cols)
    # the same mapping options for both; the CSV has no units in its header, so they are given (the
    # MDF channels declare the same ones, which a given unit must agree with)
    mapping = dict(voltage="U_batt", current="I_batt", voltage_unit="mV", speed_unit="km/h", voltage_scale=10.0)
    s_mdf = import_log(mdf, tmp_path / "mdf.mcap", mapping=LogMapping(**mapping))
    s_csv = import_log(csv, tmp_path / "csv.mcap", mapping=LogMapping(**mapping), start_time=START_ISO)
    assert s_mdf.fmt == "mdf" and s_mdf.t0_ns == s_csv.t0_ns == int(START.timestamp()) * 10**9
    assert s_mdf.columns["voltage"]["unit"] == "mV" and s_mdf.columns["speed"]["unit"] == "km/h"
    assert s_mdf.columns["time"]["source"] == "master channel" and s_mdf.batched == (rate > 2000)
    a, b = decode_all(tmp_path / "mdf.mcap"), decode_all(tmp_path / "csv.mcap")
    info = "/racecar/log_info"
    assert set(a) == set(b) and info in a
    for topic in sorted(set(a) - {info}):
        print(f"{topic}: {len(a[topic])} messages from MDF, {len(b[topic])} from CSV")
        assert len(a[topic]) == len(b[topic]) > 0
        assert a[topic] == b[topic], topic  # log time, publish time and every field
    assert {s_mdf.topics[k]["count"] for k in s_mdf.topics} == {s_csv.topics[k]["count"] for k in s_csv.topics}
    print(s_mdf.summary())


def test_mdf_mapping_by_name_units_and_groups(tmp_path):
    t = np.arange(100) / 100.0
    p = write_mdf(tmp_path / "named.mf4", t, {"battery_voltage": (np.full(100, 47.5), "V"),
                                               "pack_current": (np.full(100, 2000.0), "mA")},
                  extra_groups=[{"CellTemp": (np.arange(10) / 10.0, np.full(10, 30.0), "degC")}])
    d = read_logger_file(p)  # recognised by name, the group with the voltage found, units from the file
    assert d.columns["voltage"]["name"] == "battery_voltage" and d.columns["group"]["index"] == 0
    np.testing.assert_allclose(d.i, 2.0)
    np.testing.assert_allclose(d.t, t)
    assert d.absolute_time and d.t0_ns == int(START.timestamp()) * 10**9
    d = read_logger_file(p, mapping=LogMapping(tdms_group="Logger", voltage="battery_voltage", voltage_scale=2.0,
                                               voltage_offset_v=0.5))
    np.testing.assert_allclose(d.u, 95.5)
    assert read_logger_file(p, mapping=LogMapping(tdms_group="0")).columns["group"]["index"] == 0


def test_mdf_errors_name_the_channel_and_what_was_expected(tmp_path):
    t = np.arange(50) / 100.0
    p = write_mdf(tmp_path / "run.mf4", t, {"ai0": (np.full(50, 4.8), "V"), "ai1": (np.full(50, 1.0), "V")})
    with pytest.raises(LogImportError, match=r"MDF channel group 0 \('Logger'\): no voltage channel: channels "
                                             r"found: 'time', 'ai0', 'ai1'.*--tdms-voltage-channel"):
        import_log(p, tmp_path / "x.mcap")
    with pytest.raises(LogImportError, match=r"voltage channel 'ai7' not found; channels found: 'time', 'ai0', 'ai1'"):
        import_log(p, tmp_path / "x.mcap", mapping=LogMapping(voltage="ai7"))
    with pytest.raises(LogImportError, match=r"voltage 'ai0' declares unit 'V' but 'mV' was given"):
        import_log(p, tmp_path / "x.mcap", mapping=LogMapping(voltage="ai0", voltage_unit="mV"))
    # a start_time replaces the header's start (noted); only date-times in the time channel refuse it
    data = read_logger_file(p, mapping=LogMapping(voltage="ai0"), start_time="2025-01-01")
    assert data.t0_ns == 1_735_689_600 * 10**9 and any("replaced by start_time" in n for n in data.notes)
    with pytest.raises(LogImportError, match=r"MDF channel group 'Battery' not found; groups present .*0 \('Logger'\)"):
        import_log(p, tmp_path / "x.mcap", mapping=LogMapping(voltage="ai0", tdms_group="Battery"))
    q = write_mdf(tmp_path / "two.mf4", t, {"U": (np.full(50, 48.0), "V")},
                  extra_groups=[{"U": (t, np.full(50, 47.0), "V")}])
    with pytest.raises(LogImportError, match=r"2 MDF channel groups .* more than one has a matching voltage channel"):
        import_log(q, tmp_path / "x.mcap")
    r = write_mdf(tmp_path / "unit.mf4", t, {"voltage": (np.full(50, 48.0), "degC")})
    with pytest.raises(LogImportError, match=r"voltage channel 'voltage' has unit 'degC', not a voltage unit"):
        import_log(r, tmp_path / "x.mcap")
    bad = tmp_path / "bad.mf4"
    bad.write_text("time,voltage\n0,48\n")
    with pytest.raises(LogImportError, match=r"not an ASAM MDF file \(it starts with b'time,vol'\)"):
        import_log(bad, tmp_path / "x.mcap")
    junk = tmp_path / "junk.mf4"
    junk.write_bytes(b"MDF     4.10    " + bytes(48))
    with pytest.raises(LogImportError, match="not a readable MDF file"):
        import_log(junk, tmp_path / "x.mcap")
    with pytest.raises(LogImportError, match="not an ASAM MDF file"):
        import_log(tmp_path / "bad.mf4", tmp_path / "x.mcap", fmt="mdf")
    assert not (tmp_path / "x.mcap").exists()


def test_import_log_command_reads_mdf(tmp_path, capsys):
    from racecar_sim_ros.cli.main import main

    t = np.arange(200) / 100.0
    p = write_mdf(tmp_path / "run.dat.mf4", t, {"ai0": (np.full(200, 4.8), "V")})
    rc = main(["import-log", str(p), "--out", str(tmp_path / "r.mcap"), "--tdms-voltage-channel", "ai0",
               "--voltage-scale", "10"])
    out = capsys.readouterr().out
    assert rc == 0 and "(mdf)" in out and "voltage 'ai0' [V] x 10" in out and "x 200" in out
    copy = tmp_path / "run.bin"
    copy.write_bytes(p.read_bytes() if hasattr(p, "read_bytes") else open(p, "rb").read())
    rc = main(["import-log", str(copy), "--format", "mdf", "--out", str(tmp_path / "s.mcap"), "--voltage-column",
               "ai7"])
    err = capsys.readouterr().err
    assert rc == 2 and "voltage channel 'ai7' not found; channels found: 'time', 'ai0'" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
