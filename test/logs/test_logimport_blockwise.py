"""import-log block by block (logs.logimport.blockwise, measured.series_scan) and compare-log by its
window (logs.logimport.log_window): the same MCAP and the same comparison as the whole-file path,
read back with the mcap library's own reader."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from racecar_sim_ros.logs.logimport import (ImportOptions, LogImportError, LogMapping, import_log, read_log_mcap,
                                            read_logger_file, write_log_mcap)
from racecar_sim_ros.logs.logimport import blockwise, csv_reader
from racecar_sim_ros.measured import validate_series
from racecar_sim_ros.measured import series_scan
from racecar_sim_ros.measured.series_scan import ScanRefused, SeriesScan, StepCounts

REPO = Path(__file__).resolve().parents[2]
SAMPLE_CSV = REPO / "data" / "sample_voltage_log.csv"
SAMPLE_MCAP = REPO / "data" / "sample_voltage_log.mcap"
SAMPLE_MAP = LogMapping(voltage="ai0", voltage_scale=10.0)


def records(path: Path) -> tuple[list, list, list]:
    """(schemas, channels, messages) of an MCAP as the mcap library reads them."""
    with open(path, "rb") as fh:
        r = make_reader(fh)
        msgs = [(ch.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, ch, m in r.iter_messages(
            log_time_order=False)]
        s = r.get_summary()
    schemas = sorted((x.name, x.encoding, x.data) for x in s.schemas.values())
    channels = sorted((c.topic, c.message_encoding) for c in s.channels.values())
    return schemas, channels, msgs


def whole(src: Path, out: Path, mapping: LogMapping | None = None, options: ImportOptions | None = None,
          start_time=None, info=None):
    """The whole-file path: the file read into arrays, then written."""
    o = options or ImportOptions()
    data = read_logger_file(src, mapping=mapping, start_time=start_time, repair=o.bad_samples != "error")
    return write_log_mcap(data, out, o, info)


def blocks(src: Path, out: Path, mapping: LogMapping | None = None, options: ImportOptions | None = None,
           start_time=None, info=None):
    """The block-wise path (None when it declines the file)."""
    return blockwise.import_csv_blockwise(src, out, mapping or LogMapping(), options or ImportOptions(), start_time,
                                          info)


def write_csv(p: Path, header: str, cols, fmts) -> Path:
    with open(p, "w") as fh:
        fh.write(header + "\n")
        fh.writelines(",".join(f % x for f, x in zip(fmts, row)) + "\n" for row in zip(*cols))
    return p


@pytest.fixture
def small_blocks(monkeypatch):
    """Read and spool blocks much shorter than a batch and a speed block spans, at odd sizes."""
    monkeypatch.setattr(csv_reader, "BLOCK_ROWS", 97)
    monkeypatch.setattr(blockwise, "SPOOL_ROWS", 61)


def test_the_sample_csv_imports_block_wise_to_the_committed_mcap_message_for_message(tmp_path, small_blocks):
    """The committed sample MCAP was written by the whole-file import (scripts/make_sample_log.py):
    block by block gives the same records (NaNs, spikes and the gap included)."""
    committed = read_log_mcap(SAMPLE_MCAP).info
    info = {k: committed[k] for k in ("synthetic", "description", "generator", "truth")}
    s = blocks(SAMPLE_CSV, tmp_path / "b.mcap", SAMPLE_MAP, ImportOptions(bad_samples="keep"), info=info)
    assert s is not None
    assert records(tmp_path / "b.mcap") == records(SAMPLE_MCAP)
    assert s.report["nan_dropped"] == 8 and s.report["out_of_range_dropped"] == 5 and len(s.report["gaps"]) == 1


def _cases(d: Path) -> dict:
    rng = np.random.default_rng(7)
    n = 6000
    t = np.arange(n) * 1e-4  # 10 kHz: VoltageSamples batches
    u, i, v = 40 + rng.normal(0, 0.1, n), 20 + rng.normal(0, 1, n), np.linspace(0, 20, n)
    t_gap = t.copy()
    t_gap[3333:] += 0.5
    t_jump = np.arange(n) * 1e-3
    t_jump[2000:] += 3.0  # a jump far ahead that the next stamp leaves further behind: rejected alone ...
    t_jump[2001:] += 10.0  # ... and a logger pause (a sustained jump: kept)
    t_jump[4000:] += 5.0  # another pause
    u_bad = u.copy()
    u_bad[[10, 500, 4000]] = np.nan
    u_bad[[77, 3000]] = 250.0
    i_nan = i.copy()
    i_nan[[5, 6, 700]] = np.nan
    return {
        "clean 10 kHz, current, speed": (write_csv(d / "a.csv", "time [s],voltage [V],current [A],speed [km/h]",
                                                   (t, u, i, v), ("%.6f", "%.5f", "%.3f", "%.3f")), {}),
        "gap, keep": (write_csv(d / "b.csv", "time [ms],voltage [V],current [A]", (t_gap * 1e3, u_bad, i_nan),
                                ("%.4f", "%.5f", "%.3f")), dict(options=ImportOptions(bad_samples="keep"))),
        "jumps far ahead, keep, 1 kHz": (write_csv(d / "c.csv", "t,u,i,speed", (t_jump, u_bad, i, v),
                                                   ("%.4f", "%.5f", "%.3f", "%.3f")),
                                         dict(options=ImportOptions(bad_samples="keep", speed_rate_hz=7.0),
                                              start_time=1.7e9)),
        "no current, odd batches, start time": (write_csv(d / "e.csv", "t,u", (t, u), ("%.6f", "%.5f")),
                                                dict(options=ImportOptions(batch_s=0.0137),
                                                     start_time="2025-06-14T10:00:00")),
        "date-times, mV, max gap": (write_csv(d / "f.csv", "time,voltage [mV]",
                                              (np.datetime64("2025-06-14T10:00:00", "ns")
                                               + (t_gap * 1e9).astype("timedelta64[ns]"), u * 1000),
                                              ("%s", "%.2f")),
                                    dict(mapping=LogMapping(time_unit="datetime"),
                                         options=ImportOptions(bad_samples="keep", max_gap_s=0.2))),
    }


def test_block_wise_and_whole_file_import_write_the_same_records(tmp_path, small_blocks):
    for name, (src, kw) in _cases(tmp_path).items():
        a = blocks(src, tmp_path / f"{src.stem}-blocks.mcap", **kw)
        assert a is not None, name
        b = whole(src, tmp_path / f"{src.stem}-whole.mcap", **kw)
        assert records(tmp_path / f"{src.stem}-blocks.mcap") == records(tmp_path / f"{src.stem}-whole.mcap"), name
        da, db = a.as_dict(), b.as_dict()
        da.pop("out"), db.pop("out")
        assert da == db, name
    assert not [p for p in tmp_path.iterdir() if ".spool-" in p.name]  # the spools are gone


def test_what_the_block_wise_import_declines_goes_the_whole_file_way_with_its_error(tmp_path, small_blocks):
    """A refusal names the file row as the whole-file path does; drop mode and a time step back are
    taken whole; nothing is left behind."""
    rng = np.random.default_rng(3)
    t, u = np.arange(3000) * 1e-3, 40 + rng.normal(0, 0.1, 3000)
    u[2500] = np.nan
    src = write_csv(tmp_path / "nan.csv", "time [s],voltage [V]", (t, u), ("%.4f", "%.5f"))
    assert blocks(src, tmp_path / "x.mcap") is None
    with pytest.raises(LogImportError) as e1:
        import_log(src, tmp_path / "x.mcap")
    with pytest.raises(LogImportError) as e2:
        whole(src, tmp_path / "x.mcap")
    assert str(e1.value) == str(e2.value) and "u[2500] is line 2502" in str(e1.value)
    back = t.copy()
    back[1000] = back[998]
    src = write_csv(tmp_path / "back.csv", "time [s],voltage [V]", (back, 40 + 0 * t), ("%.4f", "%.5f"))
    assert blocks(src, tmp_path / "y.mcap", options=ImportOptions(bad_samples="keep")) is None
    assert blockwise.whole_file_reason("csv", ImportOptions(bad_samples="drop")) is not None
    assert blockwise.whole_file_reason("tdms", ImportOptions()) is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["back.csv", "nan.csv"]


# ------------------------------------------------------------------------------- the scan = the validator

steps = st.lists(st.one_of(st.just(1e-3), st.just(1e-3), st.just(1e-3), st.just(0.0), st.just(-2e-3),
                           st.just(0.05), st.just(2.5), st.just(40.0), st.floats(1e-4, 2e-3)),
                 min_size=2, max_size=300)
values = st.one_of(st.just(40.0), st.floats(30, 50), st.just(float("nan")), st.just(250.0), st.just(-1.0))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=steps, vals=st.lists(values, min_size=300, max_size=300), block=st.integers(1, 40),
       nan_t=st.lists(st.integers(0, 299), max_size=3), max_gap=st.sampled_from([None, 0.01, 1.0]))
def test_the_scan_reports_what_validate_series_reports(steps, vals, block, nan_t, max_gap):
    """Counts, gaps, thresholds, period and the notes, on series with NaN, out-of-range values,
    repeats, steps back, lone stamps far ahead, pauses and gaps, read in blocks of any size."""
    t = np.cumsum(np.array(steps))
    u = np.array(vals[:t.size])
    for k in nan_t:
        if k < t.size:
            t[k] = np.nan
    kw = dict(u_min_v=0.0, u_max_v=100.0, max_gap_s=max_gap, gap_factor=10.0)
    try:
        _, _, want = validate_series(t, u, repair=True, max_drop_fraction=0.999999, **kw)
    except Exception:
        want = None
    scan = SeriesScan(kw["u_min_v"], kw["u_max_v"], max_gap, 10.0)
    cuts = list(range(0, t.size, block)) + [t.size]
    for a, b in zip(cuts[:-1], cuts[1:]):
        scan.add(t[a:b], u[a:b])
    scan.order_pass(lambda: ((t[a:b], u[a:b]) for a, b in zip(cuts[:-1], cuts[1:])))
    got, problems = scan.report(repair=True)
    if want is None:  # the validator refused it: fewer than 2 samples left, or all of them bad
        assert got.n_out < 2 or got.dropped > 0.999999 * got.n_in
        return
    got.notes = problems
    a, b = got.as_dict(), want.as_dict()
    assert json.dumps(a, default=repr, sort_keys=True) == json.dumps(b, default=repr, sort_keys=True)


@given(st.lists(st.sampled_from([1e-3, 1e-3 + 1e-12, 2e-3, 0.5, 1e-3 - 1e-12]), min_size=1, max_size=200))
def test_the_median_of_the_step_counts_is_numpys(xs):
    c = StepCounts()
    x = np.array(xs)
    for k in range(0, x.size, 7):
        c.add(x[k:k + 7])
    assert c.median() == float(np.median(x))


def test_a_jittering_clock_is_not_scanned(monkeypatch):
    monkeypatch.setattr(series_scan, "MAX_DISTINCT_STEPS", 100)
    c = StepCounts()
    with pytest.raises(ScanRefused):
        c.add(np.random.default_rng(1).uniform(0.9e-3, 1.1e-3, 500))


# -------------------------------------------------------------------------------- compare-log by the window

@pytest.fixture(scope="module")
def long_log(tmp_path_factory):
    """The sample log's 14 s repeated ten times (140 s: longer than a window and its margins)."""
    d = tmp_path_factory.mktemp("long")
    lines = SAMPLE_CSV.read_text().splitlines()
    head = [ln for ln in lines if not ln[:1].isdigit()]
    body = [ln.split(",", 1) for ln in lines if ln[:1].isdigit()]
    with open(d / "long.csv", "w") as fh:
        fh.write("\n".join(head) + "\n")
        for r in range(10):
            fh.writelines(f"{float(a) + 14.0 * r:.3f},{b}\n" for a, b in body)
    import_log(d / "long.csv", d / "long.mcap", mapping=SAMPLE_MAP, options=ImportOptions(bad_samples="keep"))
    yield d / "long.mcap"
    shutil.rmtree(d, ignore_errors=True)


@pytest.mark.parametrize("kw", [dict(t_launch=14.5, t_end=17.0), dict(t_launch=100.0), dict(),
                                dict(supply="measured", t_launch=30.0, t_end=33.0)])
def test_compare_log_by_the_window_is_the_whole_read_comparison(long_log, kw):
    from racecar_sim_ros.analysis.logcompare import compare_log, compare_log_file

    a = compare_log(read_log_mcap(long_log), **kw)
    b = compare_log_file(long_log, **kw)
    assert json.dumps(a.as_dict(), default=repr) == json.dumps(b.as_dict(), default=repr)
    for f in ("t", "u", "t_i", "i", "t_v", "v"):
        np.testing.assert_array_equal(getattr(a.log, f), getattr(b.log, f))
    assert b.log.counts == a.log.counts and b.log.t0_ns == a.log.t0_ns
    if kw.get("t_end"):
        assert b.log.t.size < 0.2 * read_log_mcap(long_log).t.size  # only the window was kept
