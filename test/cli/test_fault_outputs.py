"""Fault corpus (issue 25), outputs: no command writes over one of its inputs or over a raw log,
and every output goes through a temporary file and an atomic rename.

Before: ``import-log x.csv --out x.csv`` returned 0 and the raw log was replaced by the MCAP;
``--out`` naming another logger file replaced that one. Now both are one line (exit 2) before
anything is read, and the files are as they were. A write the OS refuses (here RLIMIT_FSIZE in a
child process: the file-size limit of a real kernel, no mock) leaves the previous output whole and
no temporary file behind.
"""
import hashlib
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from racecar_sim_ros.cli.main import main
from racecar_sim_ros.model import outputs

REPO = Path(__file__).resolve().parents[2]
SAMPLE_CSV = REPO / "data" / "sample_voltage_log.csv"
IMPORT = ["--voltage-column", "ai0", "--voltage-scale", "10", "--repair"]


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _refused(capsys, argv, *needles):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, (rc, err)
    for n in needles:
        assert n in err[0], err
    return err[0]


def test_import_log_never_writes_over_its_input_or_a_raw_log(tmp_path, capsys):
    raw = tmp_path / "run3.csv"
    shutil.copy(SAMPLE_CSV, raw)
    other = tmp_path / "run4.csv"
    shutil.copy(SAMPLE_CSV, other)
    link = tmp_path / "same.mcap"
    link.symlink_to(raw)
    before = _digest(raw)
    _refused(capsys, ["import-log", str(raw), "--out", str(raw), *IMPORT], f"output {raw} is the input")
    _refused(capsys, ["import-log", str(raw), "--out", str(link), *IMPORT], f"output {link} is the input")
    _refused(capsys, ["import-log", str(raw), "--out", str(other), *IMPORT], f"output {other}",
             "not an MCAP file")
    assert _digest(raw) == before and _digest(other) == before and link.is_symlink()
    # an MCAP output is written, and a second import replaces it by a rename (an MCAP may be replaced)
    out = tmp_path / "run3.mcap"
    assert main(["import-log", str(raw), "--out", str(out), *IMPORT]) == 0
    first = out.stat().st_ino
    with open(out, "rb") as held:  # a reader of the previous file keeps it whole: the new one is renamed in
        assert main(["import-log", str(raw), "--out", str(out), *IMPORT]) == 0
        assert held.read() == out.read_bytes() and out.stat().st_ino != first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run3.csv", "run3.mcap", "run4.csv", "same.mcap"]
    capsys.readouterr()


def test_calibrate_does_not_write_the_car_over_its_car_file(tmp_path, capsys):
    car = tmp_path / "car.yaml"
    shutil.copy(REPO / "config" / "default_car.yaml", car)
    before = _digest(car)
    _refused(capsys, ["calibrate", "--car", str(car), "--write", str(car), "--no-progress"],
             f"output {car} is the input")
    assert _digest(car) == before


WRITER = textwrap.dedent("""
    import resource, sys
    from racecar_sim_ros.model.encoding import write_json
    resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))  # the kernel refuses a larger file (EFBIG)
    try:
        write_json(sys.argv[1], {"rows": list(range(5000))})
    except OSError as e:
        print("REFUSED", e.errno, flush=True)
""")


def test_a_refused_write_leaves_the_previous_output_and_no_temporary_file(tmp_path):
    out = tmp_path / "report.json"
    out.write_text('{"previous": true}\n')
    got = subprocess.run([sys.executable, "-c", WRITER, str(out)], capture_output=True, text=True, timeout=120)
    assert got.stdout.startswith("REFUSED 27"), (got.stdout, got.stderr)  # EFBIG
    assert out.read_text() == '{"previous": true}\n'
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]


def test_replacing_renames_on_success_only_and_keeps_the_usual_mode(tmp_path):
    out = tmp_path / "run.csv"
    with pytest.raises(RuntimeError):
        with outputs.replacing(out) as tmp:
            assert tmp.parent == out.parent and tmp.suffix == ".csv" and tmp != out
            tmp.write_text("half")
            raise RuntimeError("the writer failed")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    outputs.write_text(out, "t [s]\n0\n")
    umask = os.umask(0)
    os.umask(umask)
    assert out.read_text() == "t [s]\n0\n" and stat.S_IMODE(out.stat().st_mode) == 0o666 & ~umask
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(outputs.OutputError, match="not a regular file"):
        outputs.write_text(fifo, "x")
    with outputs.reading([out]):
        with pytest.raises(outputs.OutputError, match="is the input"):
            outputs.write_text(out, "over the input")
    assert out.read_text() == "t [s]\n0\n"


def test_main_job_does_not_record_over_the_log_it_replays(tmp_path, capsys):
    job = tmp_path / "job"
    job.mkdir()
    log = job / "run.mcap"  # the previous job's recording, replayed again into the same folder
    shutil.copy(REPO / "data" / "sample_voltage_log.mcap", log)
    before = _digest(log)
    _refused(capsys, ["main-job", "--log", str(log), "--out", str(job), "--no-progress"],
             f"output {log} is the input")
    assert _digest(log) == before and sorted(p.name for p in job.iterdir()) == ["run.mcap"]
