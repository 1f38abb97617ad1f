"""Issues 23 and 25 through the command line (``cli.main.main``): damaged MCAP in compare-log and
main-job, and import-log's world of files.

* compare-log and main-job on a corrupted chunk: tracebacks before (ZstdError), and main-job's and
  compare-log's messages told the user to "Pass allow_truncated", an option they do not have; now
  one line naming file, chunk and offset, exit 2, and ``--allow-truncated`` in every command;
* import-log: a 50 MB CSV cell was a ``_csv.Error`` traceback and ``time [ns]`` past 2038 a
  ``struct.error`` traceback; a folder and /dev/zero were "no such file".
"""
from pathlib import Path

import numpy as np
import pytest

import mcap_corpus as corpus
from racecar_sim_ros.cli.main import main
from racecar_sim_ros.logs.logimport import ImportOptions, LogMapping, import_log

REPO = Path(__file__).resolve().parents[2]
SAMPLE_MCAP = REPO / "data" / "sample_voltage_log.mcap"


def one_line(capsys, command, *argv):
    capsys.readouterr()
    rc = main([command, *map(str, argv)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 2 and len(err) == 1 and err[0].startswith(f"racecar_sim {command}: error: "), (rc, err)
    return err[0]


@pytest.fixture
def damaged_sample(tmp_path):
    """The sample log with its second chunk corrupted; (path, byte offset of that chunk)."""
    bad = tmp_path / "damaged.mcap"
    return bad, corpus.corrupt_chunk(SAMPLE_MCAP, bad, k=1)


def test_compare_log_names_the_damage_in_one_line(tmp_path, capsys, damaged_sample):
    bad, off = damaged_sample
    line = one_line(capsys, "compare-log", bad, "--out", tmp_path / "cmp")
    assert str(bad) in line and f"at byte {off}" in line and "chunk" in line and "--allow-truncated" in line
    assert "Pass allow_truncated" not in line


def test_compare_log_allow_truncated_uses_what_comes_before(tmp_path, capsys, damaged_sample):
    bad, off = damaged_sample
    capsys.readouterr()
    rc = main(["compare-log", str(bad), "--allow-truncated", "--out", str(tmp_path / "cmp")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert f"compare-log: note: {bad}: stopped at byte {off}" in cap.err
    assert (tmp_path / "cmp" / "compare.json").is_file()


def test_main_job_refuses_a_damaged_log_before_starting_anything(tmp_path, capsys, damaged_sample):
    bad, off = damaged_sample
    line = one_line(capsys, "main-job", "--log", bad, "--out", tmp_path / "out")
    assert str(bad) in line and f"at byte {off}" in line and "--allow-truncated" in line
    assert not (tmp_path / "out").exists()


def test_a_50_mb_csv_cell_is_one_line_with_its_line(tmp_path, capsys):
    p = tmp_path / "huge_cell.csv"
    with open(p, "w") as f:
        f.write("time [s],voltage [V]\n0.000,48.0\n0.001,\"" + "9" * (50 * 2**20) + "\"\n0.002,48.0\n")
    line = one_line(capsys, "import-log", p, "--out", tmp_path / "x.mcap")
    assert f"{p} line 3" in line and "longer than" in line
    assert not (tmp_path / "x.mcap").exists()


def test_time_in_ns_past_2038_is_one_line(tmp_path, capsys):
    p = tmp_path / "ns.csv"
    t0 = 2_200_000_000 * 10**9  # 2039-09-18
    p.write_text("time [ns],voltage [V]\n" + "".join(f"{t0 + k * 10**6},48.0\n" for k in range(10)))
    line = one_line(capsys, "import-log", p, "--out", tmp_path / "x.mcap")
    assert f"{p} line 2" in line and "beyond what a ROS stamp holds" in line and "2038-01-19" in line


def test_time_in_ns_before_2038_is_imported(tmp_path):
    p = tmp_path / "ns.csv"
    t0 = 1_750_000_000 * 10**9
    p.write_text("time [ns],voltage [V]\n" + "".join(f"{t0 + k * 10**6},48.0\n" for k in range(10)))
    s = import_log(p, tmp_path / "x.mcap", options=ImportOptions())
    assert s.n_written == 10 and s.topics["/racecar/battery"]["count"] == 10


def test_a_folder_is_refused_as_a_folder(tmp_path, capsys):
    line = one_line(capsys, "import-log", tmp_path, "--out", tmp_path / "x.mcap")
    assert f"{tmp_path}: is a folder" in line and "no such file" not in line


def test_dev_zero_is_refused_as_not_a_regular_file(tmp_path, capsys):
    line = one_line(capsys, "import-log", "/dev/zero", "--out", tmp_path / "x.mcap")
    assert "/dev/zero: not a regular file" in line and "no such file" not in line


def test_a_csv_read_in_blocks_keeps_line_numbers_and_values(tmp_path, monkeypatch):
    """Rows over several read blocks: the values are those written and an error names its line."""
    from racecar_sim_ros.logs.logimport import csv_reader, read_logger_file

    monkeypatch.setattr(csv_reader, "BLOCK_ROWS", 7)
    p = tmp_path / "blocks.csv"
    u = 40.0 + np.arange(50) / 100.0
    p.write_text("# comment\ntime [s],voltage [V]\n" + "".join(f"{k / 1000:.3f},{x:.2f}\n" for k, x in enumerate(u)))
    d = read_logger_file(p, mapping=LogMapping())
    np.testing.assert_array_equal(d.u, np.round(u, 2))
    assert d.rows[0] == 3 and d.rows[-1] == 52
    p.write_text(p.read_text().replace("0.040,40.40", "0.040,forty"))
    with pytest.raises(Exception, match=r"line 43: voltage column 'voltage \[V\]' = 'forty' is not a number"):
        read_logger_file(p, mapping=LogMapping())
