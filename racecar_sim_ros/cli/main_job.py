"""``racecar_sim main-job``: the whole pit workflow (see racecar_sim_ros.app.main_job)."""
from __future__ import annotations

from pathlib import Path

from racecar_sim_ros.cli.common import Command, add_car_args, add_progress_arg


def add_arguments(ap) -> None:
    ap.add_argument("--log", help="measured-voltage MCAP to replay (default: the shipped synthetic sample; "
                    "make one from your logger's CSV/TDMS with `racecar_sim import-log`)")
    add_car_args(ap, overrides=False)
    ap.add_argument("--out", default="out/main_job", help="report folder (default: out/main_job)")
    ap.add_argument("--rate", type=float, default=0.0, help="replay speed factor (default 0: as fast as the "
                    "nodes take it, without loss; 1 = the log's own timing)")
    ap.add_argument("--foxglove", nargs="?", const=8765, type=int, metavar="PORT", help="also serve the graph to "
                    "Foxglove while the job runs (foxglove_bridge on ws://127.0.0.1:PORT, default 8765; layout: "
                    "config/foxglove/pit_layout.json)")
    ap.add_argument("--allow-truncated", action="store_true",
                    help="replay what comes before the damage of a damaged or truncated --log")
    add_progress_arg(ap, help="no step-by-step progress")


def run(a) -> int:
    """The command: run the job, print where everything is and the headline numbers."""
    from racecar_sim_ros.app.main_job import run_main_job

    rep = run_main_job(a.out, a.log, a.car, a.rate, a.no_progress, foxglove_port=a.foxglove,
                       allow_truncated=a.allow_truncated)
    out = Path(a.out).resolve()
    print(f"\nreport:    {out / 'report.md'}\ndata:      {out / 'report.json'}\nrecording: {rep['mcap']}\n"
          f"plots:     " + ", ".join(rep["figures"].values()) + f"\nnode logs: {out / 'logs'}")
    q40 = rep["optimizer"].get("40kmh_exact_measured", {})
    q100 = rep["optimizer"].get("100m_exact_measured", {})
    s40 = rep["optimizer"].get("40kmh_sprocket_measured", {})
    s100 = rep["optimizer"].get("100m_sprocket_measured", {})
    if q40.get("success") and q100.get("success"):
        print(f"best i12 on the measured voltage: 0 -> 40 km/h {q40['optimum_ratio']:.4f} "
              f"({q40['objective_at_optimum']:.3f} s, sprockets {s40.get('z1')}/{s40.get('z2')}), 100 m "
              f"{q100['optimum_ratio']:.4f} ({q100['objective_at_optimum']:.3f} s, sprockets "
              f"{s100.get('z1')}/{s100.get('z2')}); inputs to measure precisely: " + ", ".join(rep["filtering"]["kept"]))
    return 0


COMMANDS = [Command("main-job", "the whole pit workflow: node suite, log replay, filtering process, "
                    "gear ratio and sprockets, one MCAP, a report folder", add_arguments, run)]
