"""Sweep the suite's readers over public files of other tools: DBCs (e.g. commaai/opendbc) through
the CAN source on python-can's virtual bus, TDMS (npTDMS's test files) and MDF (asammdf's test
files) through import-log. Prints per format: read, refused (one line, with the reason), broken
(anything else: a crash), and for the DBCs the fault values that reached the published samples.

The sources are git directories (as the `fetch` tool leaves them) or plain folders; nothing is
copied into the repository. Run in the project's environment (scripts/env.sh: the MCAP writer
needs the message definitions):

    python scripts/sweep_public_files.py --dbc /work/.mirror/commaai+opendbc/repo \\
        --tdms /work/.mirror/adamreeve+npTDMS/repo --mdf /work/.mirror/danielhrisca+asammdf/repo

For each DBC, every message with signals is checked as configure checks the mapped message, with
its signal with the most value-table entries (else its first) as the voltage, and judged on
frames: one per value-table entry, one beyond the declared [min, max] (where the raw range allows),
one good frame. The message with the most value-table entries then goes through the CAN source on
python-can's virtual bus (what the bridge publishes to filter_node). A fault value "reaches
filter_node" if a decoded or published sample came from a frame that was not the good one.
For TDMS and MDF files, every numeric channel of every group is imported in turn as the voltage
(with --repair semantics, u range 0..1e9 V, so any number is a candidate sample).
"""
from __future__ import annotations

import argparse
import collections
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

EXTS = {"dbc": (".dbc",), "tdms": (".tdms",), "mdf": (".mf4", ".mdf", ".mf3")}


def files_of(src: str, kind: str, out_dir: Path) -> list[Path]:
    """The files of ``kind`` under ``src``: a git directory (bare: blobs written to ``out_dir``) or a folder."""
    p = Path(src)
    ext = EXTS[kind]
    if (p / "HEAD").is_file() and (p / "objects").is_dir():
        names = subprocess.run(["git", "--git-dir", str(p), "ls-tree", "-r", "--name-only", "HEAD"], check=True,
                               capture_output=True, text=True).stdout.split("\n")
        out = []
        for n in (n for n in names if n.lower().endswith(ext)):
            data = subprocess.run(["git", "--git-dir", str(p), "show", f"HEAD:{n}"], check=True,
                                  capture_output=True).stdout
            f = out_dir / kind / n.replace("/", "__")
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_bytes(data)
            out.append(f)
        return out
    return sorted(f for f in p.rglob("*") if f.suffix.lower() in ext)


def _raw_for(sig, want_range: bool):
    """A raw value of ``sig`` beyond its declared range (``want_range``) or a good one (in range, no
    value-table entry); None when the raw range has none."""
    lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    cand = (lo, hi, hi - 1, lo + 1) if want_range else (0, 1, lo, hi, (lo + hi) // 2)
    choices = _value_table(sig)
    for r in cand:
        if r in choices:
            continue
        v = float(sig.conversion.raw_to_scaled(r, decode_choices=False))
        beyond = any(b is not None and (v < b if side < 0 else v > b) and not math.isclose(v, b, rel_tol=1e-9)
                     for side, b in ((-1, sig.minimum), (1, sig.maximum)))
        if beyond == want_range:
            return r
    return None


def _value_table(sig) -> dict:
    """The raw values of the value table as the sender sends them (a negative entry of an unsigned
    signal: all bits set), independently of the core's reading."""
    mask = (1 << sig.length) - 1
    return {(k & mask if k < 0 and not sig.is_signed else k): v for k, v in (sig.choices or {}).items()}


def _frames_for(msg, sig):
    """(frames, index of the good one or None) for the mapped ``sig`` of ``msg``."""
    import can

    base = {s.name: 0 for s in msg.signals}
    for s in msg.signals:
        if s.is_multiplexer and sig.multiplexer_ids and s.name == sig.multiplexer_signal:
            base[s.name] = sig.multiplexer_ids[0]
    raws = list(_value_table(sig))
    bad_range = _raw_for(sig, True)
    raws += [bad_range] if bad_range is not None else []
    good = _raw_for(sig, False)
    frames, good_at = [], None
    for r in raws + ([good] if good is not None else []):
        try:
            data = msg.encode({**base, sig.name: r}, scaling=False, strict=False)
        except Exception:  # cantools cannot encode this raw value in this message (a DBC error): not sent
            continue
        if r == good:
            good_at = len(frames)
        frames.append(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=msg.is_extended_frame))
    return frames, good_at


def sweep_dbc(path: Path, tally: collections.Counter, reasons: collections.Counter) -> None:
    import cantools

    from racecar_sim_ros.logs.sources import SourceError, dbc

    try:
        db = cantools.database.load_file(str(path), strict=False)
    except Exception as e:  # the file as cantools' lenient mode reads it: our configure refuses the same
        tally["dbc refused"] += 1
        reasons[f"dbc: not a readable DBC file ({type(e).__name__})"] += 1
        return
    tally["dbc read"] += 1
    mapped = []
    for msg in db.messages:  # every message, as configure checks it (the core's checks on the loaded DBC)
        if not msg.signals or msg.is_container:
            continue
        sig = max(msg.signals, key=lambda s: (len(s.choices or {}), not s.is_multiplexer))
        try:
            dbc.check_message(db, msg, msg.name, True, path.name)
            pack = dbc.PackMessage(msg, [sig.name])
        except SourceError as e:
            tally["message refused"] += 1
            reasons["message: " + _message_reason(str(e))] += 1
            continue
        except Exception as e:
            tally["message broken"] += 1
            reasons[f"BROKEN {type(e).__name__}: {e}"[:120]] += 1
            continue
        tally["message read"] += 1
        frames, good_at = _frames_for(msg, sig)
        for k, f in enumerate(frames):
            try:
                v = pack.judge(bytes(f.data))
            except Exception as e:
                tally["frames broken"] += 1
                reasons[f"BROKEN {type(e).__name__}: {e}"[:120]] += 1
                continue
            tally[f"frames {v.kind}"] += 1
            if v.kind == "decoded" and k != good_at:
                tally["fault values decoded"] += 1
        mapped.append((len(sig.choices or {}), msg, sig, frames, good_at))
    if mapped:  # the message with the most value-table entries, through the CAN source on the bus
        _over_the_bus(path, *max(mapped, key=lambda x: x[0])[1:], tally, reasons)


def _over_the_bus(path: Path, msg, sig, frames, good_at, tally: collections.Counter,
                  reasons: collections.Counter) -> None:
    import can

    from racecar_sim_ros.logs.sources import CanConfig, CanSource, SourceError

    chan = f"sweep_{os.getpid()}"
    src = CanSource(CanConfig(interface="virtual", channel=chan, dbc_file=str(path), message=msg.name,
                              voltage_signal=sig.name, rate_hz=100.0))
    try:
        src.open()
    except SourceError as e:
        tally["bus refused"] += 1
        reasons["bus: " + _shape(str(e).split(": ", 1)[-1])] += 1
        return
    car = can.Bus(interface="virtual", channel=chan)
    try:
        src.start()
        for k, f in enumerate(frames):  # one at a time: which frame a published sample came from
            car.send(f)
            n = 0
            while src.counts["frames"] < k + 1:
                b = src.read(1.0)
                n += len(b) if b is not None else 0
            tally["bus good values published" if k == good_at else "bus fault values published"] += n
        tally["bus messages"] += 1
    except Exception as e:
        tally["bus broken"] += 1
        reasons[f"BROKEN {type(e).__name__}: {e}"[:120]] += 1
    finally:
        car.shutdown()
        src.close()


def sweep_logfile(path: Path, kind: str, tally: collections.Counter, reasons: collections.Counter, tmp: Path) -> None:
    from racecar_sim_ros.logs.logimport import ImportOptions, LogImportError, LogMapping, import_log

    for group, channel in _channels(path, kind) or [(None, None)]:
        m = LogMapping(voltage=channel, tdms_group=group)
        try:
            import_log(path, tmp / "sweep.mcap", fmt=kind, mapping=m,
                       options=ImportOptions(bad_samples="drop", u_min_v=0.0, u_max_v=1e9))
            tally[f"{kind} read"] += 1
        except LogImportError as e:
            tally[f"{kind} refused"] += 1
            text = str(e)
            assert "\n" not in text, text
            reasons[f"{kind}: " + _shape(text.split(": ", 1)[-1])] += 1
        except Exception as e:
            tally[f"{kind} broken"] += 1
            reasons[f"BROKEN {kind} {path.name} {group}/{channel}: {type(e).__name__}: {e}"[:160]] += 1


def _message_reason(text: str) -> str:
    """The kind of a mapped message's refusal (cantools' strict check, or a shared id)."""
    for key, kind in (("overlapping", "not usable: signals overlap"), ("does not fit", "not usable: a signal does "
                      "not fit in the message"), ("share frame id", "messages share its frame id"),
                      ("never in one frame", "mapped signals in different multiplexer values")):
        if key in text:
            return kind
    return _shape(text.split(": ", 1)[-1])


def _shape(text: str) -> str:
    """A refusal with its names and numbers blanked: the reason, to count alike ones together."""
    text = re.sub(r"'[^']*'|\"[^\"]*\"", "'.'", text)
    text = re.sub(r"\([^()]*\)", "(.)", text)
    return re.sub(r"\b\d+(\.\d+)?(e[-+]?\d+)?\b", "N", text)[:150]


def _channels(path: Path, kind: str) -> list[tuple[str, str]]:
    """(group, channel) of every numeric channel, as the mapping names them."""
    import numpy as np

    out = []
    try:
        if kind == "tdms":
            from nptdms import TdmsFile

            for g in TdmsFile.read(str(path)).groups():
                out += [(g.name, c.name) for c in g.channels() if np.issubdtype(c.data.dtype, np.number)]
        else:
            from asammdf import MDF

            with MDF(str(path)) as mdf:
                for gi, grp in enumerate(mdf.groups):
                    master = mdf.masters_db.get(gi)
                    out += [(str(gi), c.name) for k, c in enumerate(grp.channels) if k != master]
    except Exception:  # the file itself is unreadable: import-log refuses it (counted there)
        return []
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for kind in EXTS:
        ap.add_argument(f"--{kind}", action="append", default=[], metavar="DIR", help=f"git dir or folder of {kind} files")
    args = ap.parse_args(argv)
    tally, reasons = collections.Counter(), collections.Counter()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for kind in EXTS:
            for src in getattr(args, kind):
                files = files_of(src, kind, tmp)
                tally[f"{kind} files"] += len(files)
                for f in files:
                    if kind == "dbc":
                        sweep_dbc(f, tally, reasons)
                    else:
                        sweep_logfile(f, kind, tally, reasons, tmp)
    for k, v in tally.items():
        print(f"{k}: {v}")
    print("reasons:")
    for r, n in reasons.most_common():
        print(f"  {n:5d}  {r}")
    broken = sum(v for k, v in tally.items() if "broken" in k)
    faults = tally["fault values decoded"] + tally["bus fault values published"]
    print(f"broken: {broken}, fault values decoded or published: {faults}")
    return 1 if broken or faults else 0


if __name__ == "__main__":
    sys.exit(main())
