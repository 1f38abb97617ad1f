"""Issue 16: logger-file import (``racecar_sim import-log``) and ``compare-log`` under faults.

Each fault a logger can produce is run through the real command line (``cli.main.main``) and gives
either one clear line (exit 2, naming the file, the column/channel and what was expected) or a
counted repair whose MCAP is read back with an independent reader (mcap + mcap_ros2, not the code
under test). Small text cases are the files in ``test/fault_corpus/logs/``; binary and large cases
(random bytes, UTF-16, TDMS files written with npTDMS and cut in half, a write that fails for lack
of space) are made here in ``tmp_path``.
"""
import json
import logging
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from racecar_sim_ros.cli.main import build_parser, main
from racecar_sim_ros.logs.logimport import ImportOptions, LoggerData, LogImportError, LogMapping, import_log
from racecar_sim_ros.logs.logimport.checks import check_samples, time_outliers
from racecar_sim_ros.measured import U_MAX_V, U_MIN_V

REPO = Path(__file__).resolve().parents[2]
CORPUS = REPO / "test" / "fault_corpus" / "logs"
TOPIC_BATTERY = "/racecar/battery"


def decode(path):
    """Independent reader: topic -> decoded messages (mcap's reader + mcap_ros2's CDR decoder)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out = {}
    with open(path, "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append(msg)
    return out


def stamps_s(msgs):
    return np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs])


def cli(capsys, *argv):
    capsys.readouterr()  # only what this command prints
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def assert_one_line_error(rc, err, command, *needles):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith(f"racecar_sim {command}: error: "), err
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"


# ------------------------------------------------------------------------------------------------ the corpus

REFUSED = [
    ("empty.csv", (), ["empty.csv: empty file (0 bytes)", "expected a CSV text file"]),
    ("comments_only.csv", (), ["comments_only.csv: no data", "expected a CSV text file"]),
    ("header_only.csv", (), ["header_only.csv: header only, no data rows", "'time [s]', 'U [V]'",
                             "expected one row per sample"]),
    ("mixed_decimal.csv", (), ["mixed_decimal.csv line 62: time column 'time [s]' = '0,060' uses a decimal comma",
                               "line 2 ('0.000') a decimal point", "mixed decimal separators",
                               "expected one separator throughout the column"]),
    ("mixed_decimal.csv", ("--decimal", ","), ["mixed_decimal.csv line 62", "mixed decimal separators",
                                               "given ','"]),
    ("decimal_comma_in_comma_csv.csv", (), ["decimal_comma_in_comma_csv.csv line 42: 3 cells but the header has 2 "
                                            "columns", "expected one cell per column"]),
    ("time_back_once.csv", (), ["time_back_once.csv line 102: time column 'time [s]' goes backwards: t[100] = 0.095 s "
                                "after t[99] = 0.099 s", "expected strictly increasing time"]),
    ("nan_rows.csv", (), ["nan_rows.csv line 52: time column 'time [s]' = nan", "expected a number",
                          "4 such sample(s)"]),
    ("corrupt_stamp.csv", (), ["corrupt_stamp.csv line 122: time column 'time [s]' jumps forward to t[120] = 1e+300 s",
                               "(t[121] = 0.121 s, line 123, continues from t[119] = 0.119 s)", "a corrupt time stamp",
                               "expected strictly increasing time", "counted as time outliers"]),
    ("corrupt_stamp.csv", ("--keep-bad",), ["line 122: time column 'time [s]' jumps forward", "corrupt time stamp"]),
    ("spike_480v.csv", (), ["spike_480v.csv: voltage column 'U [V]'", "first u[77] = 480.0 V", "allowed: [0, 100] V",
                            "u[77] is line 79"]),
]


@pytest.mark.parametrize("name,args,needles", REFUSED, ids=[f"{r[0]}{''.join(r[1])}" for r in REFUSED])
def test_corpus_file_is_refused_with_one_line(tmp_path, capsys, name, args, needles):
    out = tmp_path / "out.mcap"
    rc, _, err = cli(capsys, "import-log", CORPUS / name, "--out", out, *args)
    assert_one_line_error(rc, err, "import-log", *needles)
    assert not out.exists() and not (tmp_path / "out.mcap.part").exists()


REPAIRED = [
    # file, options, what the summary counts, voltage samples written
    ("corrupt_stamp.csv", ("--repair",), "bad voltage samples: 1 time outlier(s): dropped", 299),
    ("time_back_once.csv", ("--repair",), "bad voltage samples: 4 out of order; 1 duplicate time: dropped", 195),
    ("nan_rows.csv", ("--repair",), "bad voltage samples: 4 NaN/Inf: dropped", 196),
    ("spike_480v.csv", ("--repair",), "bad voltage samples: 1 out of range: dropped", 199),
    ("spike_480v.csv", ("--keep-bad",), "bad voltage samples: 1 out of range: kept as logged", 200),
    ("spike_480v.csv", ("--voltage-range", "0", "1000"), "bad voltage samples: none", 200),
    ("bom_utf8.csv", (), "bad voltage samples: none", 100),
]


@pytest.mark.parametrize("name,args,counted,n", REPAIRED, ids=[f"{r[0]}{''.join(r[1])}" for r in REPAIRED])
def test_corpus_file_is_repaired_and_counted(tmp_path, capsys, name, args, counted, n):
    out = tmp_path / "out.mcap"
    rc, text, err = cli(capsys, "import-log", CORPUS / name, "--out", out, "--json", tmp_path / "s.json", *args)
    assert rc == 0 and err == "", err
    assert counted in text and f"{n} voltage samples written" in text, text
    assert "mapping: time 'time [s]' [s], voltage 'U [V]' [V]" in text  # a BOM is not part of the column name
    bat = decode(out)[TOPIC_BATTERY]
    t = stamps_s(bat)
    assert len(bat) == n and np.all(np.diff(t) > 0) and t[-1] < 1.0
    u = np.array([m.voltage for m in bat])
    assert (u.max() == pytest.approx(480.0)) == ("--voltage-range" in args or "--keep-bad" in args)
    summary = json.loads((tmp_path / "s.json").read_text())
    assert summary["n_written"] == n
    if name == "corrupt_stamp.csv":
        assert summary["time_outliers"] == 1 and summary["report"]["out_of_order_dropped"] == 0
        assert not np.any(np.isclose(t, 0.120, atol=1e-9))  # the corrupt row is the one left out
        assert np.all(np.isclose(t, np.delete(np.arange(300) * 1e-3, 120), atol=1e-9))


def test_binary_and_utf16_files(tmp_path, capsys):
    rng = np.random.default_rng(16)
    cases = {"random.csv": rng.integers(0, 256, 4000, dtype=np.uint8).tobytes(),  # NUL bytes among them
             "high.csv": rng.integers(0x80, 0x100, 4000, dtype=np.uint8).tobytes()}  # no NUL, no text either
    for name, raw in cases.items():
        (tmp_path / name).write_bytes(raw)
        rc, _, err = cli(capsys, "import-log", tmp_path / name, "--out", tmp_path / "x.mcap")
        assert_one_line_error(rc, err, "import-log", f"{name}: binary data", "not a CSV text file",
                              "expected a CSV text file")
    # a spreadsheet's "Unicode text" export: UTF-16 with a byte-order mark, tab separated
    text = "time [s]\tU [V]\n" + "".join(f"{k * 0.01:.2f}\t{48 - 0.01 * k:.2f}\n" for k in range(50))
    (tmp_path / "u16.csv").write_bytes(text.encode("utf-16"))
    rc, out, err = cli(capsys, "import-log", tmp_path / "u16.csv", "--out", tmp_path / "u16.mcap")
    assert rc == 0 and "50 voltage samples written" in out, err
    np.testing.assert_allclose([m.voltage for m in decode(tmp_path / "u16.mcap")[TOPIC_BATTERY]],
                               48 - 0.01 * np.arange(50), atol=1e-9)


# ------------------------------------------------------------------------------------------------ time outliers

def test_time_outliers_are_isolated_forward_jumps_only():
    t = np.arange(20) * 1e-3
    one = t.copy()
    one[7] = 1e300
    assert np.flatnonzero(time_outliers(one)).tolist() == [7]
    two = t.copy()
    two[7:9] = [5.0, 5.0]  # a run of two corrupt stamps
    assert np.flatnonzero(time_outliers(two)).tolist() == [7, 8]
    first = t.copy()
    first[0] = 1e300
    assert np.flatnonzero(time_outliers(first)).tolist() == [0]
    back = np.concatenate([t[:10], t[5:]])  # the time goes back once: stream semantics, no outlier
    assert not time_outliers(back).any()
    behind = t.copy()
    behind[9] = t[6]  # one sample behind: the validator's out-of-order rule, no outlier
    assert not time_outliers(behind).any()
    jump = np.concatenate([t[:10], t[10:] + 100.0])  # a jump the next samples follow: a gap, no outlier
    assert not time_outliers(jump).any()
    nan = one.copy()
    nan[8] = np.nan  # NaN time stamps are the validator's (NaN/Inf), and do not hide the outlier
    assert np.flatnonzero(time_outliers(nan)).tolist() == [7]


@settings(max_examples=200, deadline=None)
@given(n=st.integers(10, 400), k=st.data(), value=st.floats(0.0, 1e300, allow_nan=False, allow_infinity=False))
def test_a_single_corrupt_stamp_costs_one_sample(n, k, value):
    """Property: a strictly increasing log with one time stamp replaced by any later value loses one sample;
    when the stamp is ahead of the next two samples, it is that one, a time outlier."""
    j = k.draw(st.integers(0, n - 2))
    t = np.arange(n) * 1e-3
    bad = t.copy()
    bad[j] = max(value, t[j + 1] + 1e-6)
    data = LoggerData("p.csv", "csv", bad, np.full(n, 48.0), rows=np.arange(n) + 2)
    mask, rep, n_out = check_samples(data, ImportOptions(bad_samples="drop"))
    assert n_out + rep.dropped == 1 and mask.sum() == n - 1
    if bad[j] > t[min(j + 2, n - 1)]:
        assert n_out == 1 and not mask[j]


def test_a_corrupt_first_stamp_equal_to_a_later_one_costs_one_sample():
    """Hypothesis's case of the property above: the first stamp replaced by the third's value
    ([2, 1, 2, 3, ...] ms) cost two good samples (the second out of order, the third a repeat)."""
    n = 20
    bad = np.arange(n) * 1e-3
    bad[0] = bad[2]
    assert np.flatnonzero(time_outliers(bad)).tolist() == [0]
    data = LoggerData("p.csv", "csv", bad, np.full(n, 48.0), rows=np.arange(n) + 2)
    mask, rep, n_out = check_samples(data, ImportOptions(bad_samples="drop"))
    assert n_out + rep.dropped == 1 and mask.sum() == n - 1 and not mask[0]


def _csv(path, t, u=None):
    u = np.full(t.size, 48.0) if u is None else u
    path.write_text("time [s],U [V]\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, u)))
    return path


def test_corrupt_last_stamp_is_a_clear_error(tmp_path, capsys):
    t = np.arange(100) * 1e-3
    t[-1] = 1e300  # nothing after it to contradict it: not an outlier, but no ROS stamp either
    rc, _, err = cli(capsys, "import-log", _csv(tmp_path / "last.csv", t), "--out", tmp_path / "x.mcap", "--repair")
    assert_one_line_error(rc, err, "import-log", "last.csv line 101: time column 'time [s]' = 1e+300 s is beyond what "
                          "a ROS stamp holds", "expected a time in s")


def test_many_outliers_are_still_refused_by_the_drop_fraction(tmp_path):
    t = np.arange(200) * 1e-3
    t[10:200:8] = 1e300  # 24 corrupt stamps of 200: 12 % > 10 %
    with pytest.raises(LogImportError, match=r"24 of 200 voltage samples are bad \(12.0 %\), more than max_drop_fraction "
                                        r"= 10 %: 24 time outlier\(s\), first t\[10\] = 1e\+300 s"):
        import_log(_csv(tmp_path / "many.csv", t), tmp_path / "x.mcap", options=ImportOptions(bad_samples="drop"))
    assert not (tmp_path / "x.mcap").exists()


# ------------------------------------------------------------------------------------------------ TDMS cut in half

def _tdms(path, channels, segments=1, group="Battery"):
    """A TDMS file written with npTDMS: ``channels`` name -> (data, properties), in ``segments`` segments
    (a streaming logger writes one per block)."""
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    n = len(next(iter(channels.values()))[0])
    edges = np.linspace(0, n, segments + 1).astype(int)
    with TdmsWriter(str(path)) as w:
        for s, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            objs = [RootObject({"name": "logger"}), GroupObject(group)] if s == 0 else []
            objs += [ChannelObject(group, name, data[a:b], properties=props if s == 0 else {})
                     for name, (data, props) in channels.items()]
            w.write_segment(objs)
    return path


def _cut_in_half(src, dst):
    raw = Path(src).read_bytes()
    Path(dst).write_bytes(raw[: len(raw) // 2])
    return dst


def _readable_lengths(path):
    """Channel -> samples npTDMS reads from ``path`` (its warnings about the incomplete file silenced here)."""
    from nptdms import TdmsFile
    from nptdms.log import log_manager

    level = log_manager.log_level
    log_manager.set_level(logging.ERROR)
    try:
        return {c.name: len(c) for c in TdmsFile.read(str(path)).groups()[0].channels()}
    finally:
        log_manager.set_level(level)


def test_tdms_cut_in_half_is_cut_to_the_common_length(tmp_path, capsys):
    n, rate = 10_000, 1000.0
    u, i = 48.0 - 1e-4 * np.arange(n), 5.0 + 1e-3 * np.arange(n)
    wf = {"wf_increment": 1 / rate, "wf_start_offset": 0.0}
    full = _tdms(tmp_path / "full.tdms", {"U": (u, {**wf, "unit_string": "V"}), "current": (i, {"unit_string": "A"})},
                 segments=20)
    cut = _cut_in_half(full, tmp_path / "cut.tdms")
    lengths = _readable_lengths(cut)  # npTDMS reads the incomplete last segment: the channels differ in length
    common = min(lengths.values())
    longer = {ch: k - common for ch, k in lengths.items() if k > common}
    assert longer and 0 < common < n

    rc, _, err = cli(capsys, "import-log", cut, "--out", tmp_path / "x.mcap")
    assert_one_line_error(rc, err, "import-log", "cut.tdms: the TDMS file is incomplete or damaged",
                          "Pass repair")  # one line: npTDMS's own warnings are in it, not printed as well
    rc, text, err = cli(capsys, "import-log", cut, "--out", tmp_path / "cut.mcap", "--repair")
    assert rc == 0 and err == "", err
    for ch, k in longer.items():
        assert f"truncated: {k} samples of channel {ch!r} beyond the common length dropped" in text, text
    assert f"{common} voltage samples written" in text
    bat = decode(tmp_path / "cut.mcap")[TOPIC_BATTERY]
    np.testing.assert_allclose([m.voltage for m in bat], u[:common], rtol=2e-7)  # float32 fields
    np.testing.assert_allclose([-m.current for m in bat], i[:common], rtol=2e-7)
    np.testing.assert_allclose(stamps_s(bat), np.arange(common) / rate, atol=1e-9)


def test_tdms_single_segment_cut_in_half(tmp_path, capsys):
    n = 10_000
    u = np.full(n, 48.0)
    wf = {"wf_increment": 1e-3}
    # voltage first: the readable half holds voltage samples only; the current is left out, noted
    cut = _cut_in_half(_tdms(tmp_path / "vi.tdms", {"U": (u, wf), "current": (np.ones(n), {})}), tmp_path / "vi_cut.tdms")
    nu = _readable_lengths(cut)["U"]
    rc, text, err = cli(capsys, "import-log", cut, "--out", tmp_path / "vi.mcap", "--repair")
    assert rc == 0 and err == "", err
    assert "note: current channel 'current' has no sample in the readable part of the file: imported without the " \
           "current" in text and f"{nu} voltage samples written" in text
    assert len(decode(tmp_path / "vi.mcap")[TOPIC_BATTERY]) == nu
    # time channel first: no voltage sample survived the cut
    t = np.arange(n) * 1e-3
    cut = _cut_in_half(_tdms(tmp_path / "tu.tdms", {"time": (t, {"unit_string": "s"}), "U": (u, {})}),
                       tmp_path / "tu_cut.tdms")
    rc, _, err = cli(capsys, "import-log", cut, "--out", tmp_path / "tu.mcap", "--repair")
    assert_one_line_error(rc, err, "import-log", "tu_cut.tdms: TDMS group 'Battery'", "no sample of the voltage "
                          "channel 'U'", "expected samples of the time and voltage channels")


def test_complete_tdms_with_channels_of_different_rates_is_refused_even_with_repair(tmp_path, capsys):
    src = _tdms(tmp_path / "rates.tdms", {"U": (np.full(100, 48.0), {"wf_increment": 1e-3}),
                                          "current": (np.ones(60), {})})
    rc, _, err = cli(capsys, "import-log", src, "--out", tmp_path / "x.mcap", "--repair")
    assert_one_line_error(rc, err, "import-log", "rates.tdms: TDMS group 'Battery': the channels have different "
                          "lengths (voltage 'U': 100, current 'current': 60)", "expected one sample per channel at a "
                          "common rate")


# ------------------------------------------------------------------------------------------------ writing

def test_unwritable_out_folder(tmp_path, capsys):
    src = CORPUS / "bom_utf8.csv"
    (tmp_path / "afile").write_text("x")
    rc, _, err = cli(capsys, "import-log", src, "--out", tmp_path / "afile" / "run.mcap")
    assert_one_line_error(rc, err, "import-log", f"--out {tmp_path / 'afile' / 'run.mcap'}: cannot make the output "
                          f"folder", f"{tmp_path / 'afile'} is a file, not a folder", "expected a writable folder")
    (tmp_path / "run.mcap").mkdir()
    rc, _, err = cli(capsys, "import-log", src, "--out", tmp_path / "run.mcap")
    assert_one_line_error(rc, err, "import-log", f"--out {tmp_path / 'run.mcap'}: is a folder",
                          "expected the path of the .mcap file")
    if os.geteuid() != 0:  # root writes into a read-only folder anyway
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        rc, _, err = cli(capsys, "import-log", src, "--out", ro / "run.mcap")
        assert_one_line_error(rc, err, "import-log", f"{ro / 'run.mcap'}: writing the MCAP failed")
        assert list(ro.iterdir()) == []


def _limit_file_size():  # in the child, before exec: writes beyond 40 kB fail with EFBIG instead of killing it
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))


def test_failed_write_removes_the_part_file_and_keeps_the_previous_output(tmp_path, capsys):
    n = 3000
    src = _csv(tmp_path / "run.csv", np.arange(n) * 1e-3, 48.0 - 1e-4 * np.arange(n))
    out = tmp_path / "run.mcap"
    rc, _, err = cli(capsys, "import-log", src, "--out", out)
    assert rc == 0 and out.stat().st_size > 80_000, err
    before = out.read_bytes()
    r = subprocess.run([sys.executable, "-c", "import sys; sys.path.insert(0, sys.argv[1]); "
                        "from racecar_sim_ros.cli.main import main; sys.exit(main(sys.argv[2:]))",
                        str(REPO), "import-log", str(src), "--out", str(out)],
                       preexec_fn=_limit_file_size, capture_output=True, text=True, timeout=600)
    assert_one_line_error(r.returncode, r.stderr, "import-log", f"{out}: writing the MCAP failed (File too large)",
                          "the partial run.mcap.part was removed", f"the previous {out} is unchanged")
    assert not (tmp_path / "run.mcap.part").exists()
    assert out.read_bytes() == before


# ------------------------------------------------------------------------------------------------ one voltage range

def test_one_voltage_range_for_import_and_compare(tmp_path, capsys):
    """A 480 V spike (outside measured.U_MIN_V .. U_MAX_V) is refused / counted the same way by import-log,
    compare-log and ImportOptions; --voltage-range overrides it explicitly in both commands."""
    assert (U_MIN_V, U_MAX_V) == (0.0, 100.0)
    assert (ImportOptions().u_min_v, ImportOptions().u_max_v) == (U_MIN_V, U_MAX_V)
    parser = build_parser()
    imp = parser.parse_args(["import-log", "x.csv", "--out", "x.mcap"])
    cmp_ = parser.parse_args(["compare-log", "x.mcap", "--out", "d"])
    assert tuple(imp.voltage_range) == tuple(cmp_.voltage_range) == (U_MIN_V, U_MAX_V)

    n, rate = 3000, 1000.0
    rng = np.random.default_rng(16)
    t = np.arange(n) / rate
    i = np.where(t > 0.5, 200.0 * np.exp(-(t - 0.5) / 2.0), 0.0) + 0.2 * rng.standard_normal(n)
    u = 48.0 - 0.07 * i + 0.02 * rng.standard_normal(n)
    v = np.where(t > 0.5, 6.0 * (t - 0.5), 0.0)
    u[1500] = 480.0
    src = tmp_path / "spike.csv"
    src.write_text("time [s],U [V],current [A],speed [m/s]\n"
                   + "".join(f"{t[k]:.3f},{u[k]:.4f},{i[k]:.3f},{v[k]:.4f}\n" for k in range(n)))
    out = tmp_path / "spike.mcap"
    rc, _, err = cli(capsys, "import-log", src, "--out", out)
    assert_one_line_error(rc, err, "import-log", "spike.csv: voltage column 'U [V]'", "u[1500] = 480.0 V",
                          "allowed: [0, 100] V", "u[1500] is line 1502")
    rc, text, err = cli(capsys, "import-log", src, "--out", out, "--keep-bad")
    assert rc == 0 and "bad voltage samples: 1 out of range: kept as logged" in text, err
    assert max(m.voltage for m in decode(out)[TOPIC_BATTERY]) == pytest.approx(480.0)

    rc, text, err = cli(capsys, "compare-log", out, "--quiet", "--out", tmp_path / "cmp")
    assert rc == 0, err
    assert "measured voltage (allowed 0 .. 100 V): 3000 samples -> 2999: 1 out of range dropped" in text, text
    d = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert d["u_range_v"] == [0.0, 100.0] and d["voltage_repair"]["out_of_range_dropped"] == 1
    assert d["errors"]["voltage"]["max_abs"] < 50.0  # the spike is not compared

    rc, text, err = cli(capsys, "compare-log", out, "--quiet", "--voltage-range", "0", "1000", "--out", tmp_path / "c2")
    assert rc == 0 and "measured voltage (allowed 0 .. 1000 V): 3000 samples, no problems found" in text, err
    assert json.loads((tmp_path / "c2" / "compare.json").read_text())["errors"]["voltage"]["max_abs"] > 400.0
    rc, text, err = cli(capsys, "import-log", src, "--out", tmp_path / "wide.mcap", "--voltage-range", "0", "1000")
    assert rc == 0 and "bad voltage samples: none" in text, err

    rc, _, err = cli(capsys, "compare-log", out, "--quiet", "--voltage-range", "50", "10", "--out", tmp_path / "c3")
    assert_one_line_error(rc, err, "compare-log", "spike.mcap: measured voltage (/racecar/battery), allowed 50 .. 10 V",
                          "u_max_v = 10.0 is not allowed")
    rc, _, err = cli(capsys, "import-log", src, "--out", out, "--voltage-range", "-5", "100")
    assert_one_line_error(rc, err, "import-log", "voltage range u_min_v = -5.0 .. u_max_v = 100.0 V (--voltage-range)",
                          "expected finite numbers with 0 <= min < max (default 0 100)")


def test_import_log_keeps_mapping_options_working_with_faults(tmp_path):
    """A divider (voltage_scale) is applied before the range check: 48 V behind 1:10 is 4.8 V logged."""
    src = tmp_path / "div.csv"
    src.write_text("time [s],ai0 [V]\n" + "".join(f"{k * 1e-3:.3f},{4.8 if k != 20 else 48.0:.3f}\n" for k in range(100)))
    s = import_log(src, tmp_path / "div.mcap", mapping=LogMapping(voltage="ai0", voltage_scale=10.0),
                   options=ImportOptions(bad_samples="drop"))
    assert s.report["out_of_range_dropped"] == 1 and s.n_written == 99  # 480 V after the divider
