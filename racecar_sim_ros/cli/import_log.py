"""``racecar_sim import-log`` and ``racecar_sim compare-log``: bring your own logger data.

Examples::

    racecar_sim import-log run3.csv --out run3.mcap --voltage-column ai0 --voltage-scale 10 --repair
    racecar_sim import-log run3.tdms --out run3.mcap --tdms-group Battery --tdms-voltage-channel ai0 \\
        --voltage-scale 10 --tdms-current-channel I_hall --current-unit mA
    racecar_sim import-log data/sample_voltage_log.csv --out /tmp/sample.mcap --voltage-column ai0 \\
        --voltage-scale 10 --keep-bad
    racecar_sim compare-log data/sample_voltage_log.mcap --supply measured --calibrate --out results/compare

Exit codes: 0 done, 2 bad input (one line saying which column/channel and what was expected).
"""
from __future__ import annotations

import argparse
import sys

from racecar_sim_ros.cli.common import Command, Progress, add_car_args, add_progress_arg, load_car_args


def add_voltage_range_arg(p: argparse.ArgumentParser) -> None:
    """--voltage-range: the allowed battery voltage, by default the project's one range (measured.U_MIN_V, U_MAX_V)."""
    from racecar_sim_ros.measured import U_MAX_V, U_MIN_V

    p.add_argument("--voltage-range", nargs=2, type=float, default=(U_MIN_V, U_MAX_V), metavar=("MIN", "MAX"),
                   help=f"allowed battery voltage, V (default {U_MIN_V:g} {U_MAX_V:g}: the range filter_node, "
                   "import-log and compare-log share); a sample outside is refused, or dropped / kept, counted")


def import_arguments(p: argparse.ArgumentParser) -> None:
    """Options of import-log."""
    p.add_argument("file", metavar="FILE", help="the logger file (CSV or NI TDMS)")
    p.add_argument("--out", required=True, metavar="LOG.mcap", help="the MCAP to write (ROS 2 profile, cdr)")
    p.add_argument("--format", choices=("csv", "tdms", "mdf"), help="file format (default: from the extension)")
    g = p.add_argument_group("columns / channels (default: recognised by name; a headerless CSV is "
                             "time, voltage[, current, speed] in this order)")
    g.add_argument("--time-column", "--tdms-time-channel", dest="time", metavar="NAME",
                   help="time column/channel (TDMS default: the voltage channel's wf_increment / wf_start_time)")
    g.add_argument("--voltage-column", "--tdms-voltage-channel", dest="voltage", metavar="NAME",
                   help="battery-voltage column/channel (name with or without its unit part, or a 1-based number)")
    g.add_argument("--current-column", "--tdms-current-channel", dest="current", metavar="NAME",
                   help="battery-current column/channel (positive when discharging, see --current-sign)")
    g.add_argument("--speed-column", "--tdms-speed-channel", dest="speed", metavar="NAME",
                   help="vehicle (wheel) speed column/channel")
    g.add_argument("--tdms-group", metavar="NAME", help="TDMS group (default: the only one, or the one with the "
                   "voltage channel)")
    u = p.add_argument_group("units (default: from the header / TDMS unit_string, else SI)")
    u.add_argument("--time-unit", metavar="U", help="s, ms, us, ns or datetime (ISO 8601 / TDMS timestamps)")
    u.add_argument("--voltage-unit", metavar="U", help="V or mV (of the logged reading, before --voltage-scale)")
    u.add_argument("--current-unit", metavar="U", help="A or mA")
    u.add_argument("--speed-unit", metavar="U", help="m/s, km/h or mph")
    u.add_argument("--voltage-scale", type=float, default=1.0, metavar="K",
                   help="battery voltage = K x reading + offset (a 1:10 divider in front of the ADC: 10)")
    u.add_argument("--voltage-offset-v", "--voltage-offset", type=float, default=0.0, metavar="V",
                   help="offset added after the scale (V; the bridge's voltage_offset_v)")
    u.add_argument("--current-sign", type=float, default=1.0, choices=(1.0, -1.0),
                   help="+1: the logger logs discharge as positive (default); -1: as negative")
    u.add_argument("--start-time", metavar="T", help="absolute time of t = 0 for a relative time column, or "
                   "replacing the file's start (TDMS wf_start_time, MDF header) (epoch seconds or ISO 8601, UTC); "
                   "default 0 (stamps = log time)")
    c = p.add_argument_group("CSV")
    c.add_argument("--delimiter", metavar="C", help="cell separator (default: detected among , ; tab)")
    c.add_argument("--decimal", default=".", choices=(".", ","), help="decimal separator (default .)")
    b = p.add_argument_group("bad samples (checked by measured.series.validate_series)")
    m = b.add_mutually_exclusive_group()
    m.add_argument("--repair", action="store_true", help="drop NaN / out-of-range / out-of-order voltage samples "
                   "and corrupt time stamps (time outliers), counted; accept gaps and an incomplete last TDMS "
                   "segment (channels cut to the common length, counted)")
    m.add_argument("--keep-bad", action="store_true", help="write NaN / out-of-range voltage samples as logged "
                   "(counted) so that a replay shows them to the filter node")
    add_voltage_range_arg(b)
    b.add_argument("--max-gap-s", type=float, help="a longer time step is a gap (default 10 x the sample period)")
    o = p.add_argument_group("output")
    o.add_argument("--high-rate-hz", type=float, default=2000.0, help="above this sample rate the voltage goes "
                   "in VoltageSamples batches on /racecar/battery_samples (default 2000)")
    o.add_argument("--batch-s", type=float, default=0.1, help="length of a batch (s, default 0.1)")
    o.add_argument("--speed-rate-hz", type=float, default=100.0, help="speed messages: means over blocks at this "
                   "rate (default 100; 0 = every sample)")
    o.add_argument("--frame-id", default="logger", help="header.frame_id (default logger)")
    o.add_argument("--json", metavar="FILE", help="also write the import summary as JSON")
    add_progress_arg(o, help="no progress line (shown on stderr for an import longer than a second)")


def run_import(args) -> int:
    """import-log: the logger file -> MCAP; the summary (and --json) printed."""
    from racecar_sim_ros.logs.logimport import ImportOptions, LogMapping, import_log
    from racecar_sim_ros.model.encoding import write_json

    mapping = LogMapping(time=args.time, voltage=args.voltage, current=args.current, speed=args.speed,
                         time_unit=args.time_unit, voltage_unit=args.voltage_unit, current_unit=args.current_unit,
                         speed_unit=args.speed_unit, voltage_scale=args.voltage_scale,
                         voltage_offset_v=args.voltage_offset_v, current_sign=args.current_sign,
                         tdms_group=args.tdms_group, delimiter=args.delimiter, decimal=args.decimal)
    options = ImportOptions(bad_samples="drop" if args.repair else "keep" if args.keep_bad else "error",
                            u_min_v=args.voltage_range[0], u_max_v=args.voltage_range[1], max_gap_s=args.max_gap_s,
                            high_rate_hz=args.high_rate_hz, batch_s=args.batch_s,
                            speed_rate_hz=args.speed_rate_hz or None, frame_id=args.frame_id)
    with Progress("import-log: writing", unit="msg", enabled=not args.no_progress, delay_s=1.0) as bar:
        s = import_log(args.file, args.out, fmt=args.format, mapping=mapping, options=options,
                       start_time=args.start_time, progress=bar.runs)
    print(s.summary())
    if args.json:
        write_json(args.json, s.as_dict())
        print(f"wrote {args.json}")
    return 0


def compare_arguments(p: argparse.ArgumentParser) -> None:
    """Options of compare-log."""
    p.add_argument("log", metavar="LOG.mcap", help="an MCAP with /racecar/battery (or battery_samples) and "
                   "/racecar/measured/velocity (e.g. from import-log)")
    add_car_args(p)
    p.add_argument("--supply", choices=("model", "measured"), default="model",
                   help="battery model (default) or the logged voltage as the supply")
    p.add_argument("--t-launch", type=float, metavar="S", help="launch time in the log (s from its first voltage "
                   "sample; default: detected from the current / speed)")
    p.add_argument("--t-end", type=float, metavar="S", help="end of the compared drive (default: detected)")
    p.add_argument("--launch-current", type=float, default=10.0, metavar="A",
                   help="current threshold for launch / lift-off detection (A, default 10)")
    add_voltage_range_arg(p)
    p.add_argument("--calibrate", action="store_true", help="fit R_batt / I_max to the measured speed trace "
                   "(analysis.calibration) and plot the calibrated run too")
    p.add_argument("--fit", metavar="LIST", help="what --calibrate fits (default R_batt,I_max; I_max with "
                   "--supply measured)")
    p.add_argument("--allow-truncated", action="store_true",
                   help="use what comes before the damage of a damaged or truncated log")
    add_progress_arg(p)
    p.add_argument("--out", required=True, metavar="DIR", help="write compare.png and compare.json here")


def run_compare(args) -> int:
    """compare-log: the measured run against the simulation; table printed, PNG + JSON written."""
    from racecar_sim_ros.analysis.logcompare import compare_log_file
    from racecar_sim_ros.plots.logcompare import write_comparison

    car = load_car_args(args)
    fit = tuple(f.strip() for f in args.fit.split(",") if f.strip()) if args.fit else None
    with Progress("compare-log: reading", unit="msg", enabled=not args.no_progress, delay_s=1.0) as read_bar, \
            Progress("calibrating", unit="eval", enabled=args.calibrate and not args.no_progress) as bar:
        cmp = compare_log_file(args.log, car.params, car_name=car.name, supply=args.supply, t_launch=args.t_launch,
                               t_end=args.t_end, launch_current_a=args.launch_current, allow_truncated=args.allow_truncated,
                               note=lambda text: print(f"compare-log: note: {text}", file=sys.stderr, flush=True),
                               read_progress=read_bar.runs, calibrate=args.calibrate, fit=fit,
                               u_min_v=args.voltage_range[0], u_max_v=args.voltage_range[1], progress=bar.evals)
    print(cmp.table())
    paths = write_comparison(cmp, args.out)
    print(f"wrote {paths['png']} and {paths['json']}")
    return 0


COMMANDS = [
    Command("import-log", "import a logger file (CSV / NI TDMS) into an MCAP the replay understands",
            import_arguments, run_import, description=__doc__),
    Command("compare-log", "plot a measured run (speed, current, voltage) against the simulation, "
            "with the errors; optional calibration on it", compare_arguments, run_compare),
]
