"""``racecar_sim lap``: laps of a track (docs/laps.md): summary, energy balance, per-lap table,
PNG plots with --out; --optimize answers the gear ratio (and with eco_marathon the burn/coast
speeds) for a lap task, through the optimiser's one request path (analysis.optimize.request:
what optimizer_node's service and action answer for the same fields).

    racecar_sim lap --track eco_loop --driver eco --burn-kmh 20 30 --out lap/
    racecar_sim lap --track eco_loop --optimize lap_energy
    racecar_sim lap --track eco_loop --laps 10 --time-limit-s 2400 --optimize eco_marathon

Exit codes: 0 the laps finished, 3 not finished, 2 bad input.
"""
from __future__ import annotations

from racecar_sim_ros.cli.common import Command, add_car_args, add_step_arg, load_car_args


def add_arguments(p) -> None:
    add_car_args(p)
    p.add_argument("--track", required=True, metavar="NAME|YAML",
                   help="a shipped track (oval, slalom, hilly, eco_loop) or a track file")
    p.add_argument("--laps", type=int, default=1, help="laps from standstill (default 1)")
    p.add_argument("--driver", choices=("full", "eco"), default="full",
                   help="full throttle under the corner limits, or eco: burn and coast (default full)")
    p.add_argument("--burn-kmh", type=float, nargs=2, metavar=("V_LO", "V_HI"), default=(20.0, 30.0),
                   help="eco driver: coast down to V_LO, burn up to V_HI, km/h (default 20 30)")
    p.add_argument("--optimize", choices=("lap_time", "lap_energy", "eco_marathon"),
                   help="answer the gear ratio for this task (eco_marathon: with the burn/coast speeds)")
    p.add_argument("--time-limit-s", type=float, default=0.0, help="eco_marathon: time limit of all laps, s")
    p.add_argument("--bounds", type=float, nargs=2, metavar=("LO", "HI"), default=(3.0, 5.0),
                   help="gear-ratio bounds of --optimize (default 3 5)")
    p.add_argument("--json", action="store_true", help="--optimize: print the answer as JSON")
    add_step_arg(p)
    p.add_argument("--out", metavar="DIR", help="write lap.csv and lap.png here")


def _balance_line(b: dict) -> str:
    losses = b["sum"] - b["kinetic"] - b["rotational"] - b["magnetic"] - b["potential"] - b["brakes"]
    return (f"energy [kJ]: motor drew {b['supply'] / 1e3:.2f} = kinetic {b['kinetic'] / 1e3:.2f} + rotational "
            f"{b['rotational'] / 1e3:.2f} + potential {b['potential'] / 1e3:.3f} + brakes {b['brakes'] / 1e3:.2f} "
            f"+ losses {losses / 1e3:.2f}; balance error {b['relative_error']:.1e}")


def lap_request(args):
    """The OptimizeRequest of ``--optimize`` (the one the service and the action answer alike)."""
    from racecar_sim_ros.analysis.optimize import OptimizeRequest

    eco = args.optimize != "eco_marathon" and args.driver == "eco"
    return OptimizeRequest(task=args.optimize, lower=args.bounds[0], upper=args.bounds[1], track=args.track,
                           laps=args.laps, time_limit_s=args.time_limit_s,
                           driver="eco" if args.optimize == "eco_marathon" else args.driver,
                           v_lo_kmh=args.burn_kmh[0] if eco else 0.0, v_hi_kmh=args.burn_kmh[1] if eco else 0.0)


def _optimize(args, car) -> int:
    from racecar_sim_ros.analysis.optimize import SearchContext, load_optimization_config, resolve_request, solve

    res = solve(resolve_request(lap_request(args), load_optimization_config()), car.params,
                SearchContext(dt=args.dt_s))
    print(res.to_json(with_history=False) if args.json else res.summary())
    return 0


def run(args) -> int:
    from pathlib import Path

    import numpy as np

    from racecar_sim_ros.model.laps import Driver, simulate_lap
    from racecar_sim_ros.model.track import load_track

    car = load_car_args(args)
    if args.optimize:
        return _optimize(args, car)
    track = load_track(args.track)
    driver = Driver.eco(*args.burn_kmh) if args.driver == "eco" else Driver()
    lap = simulate_lap(car.params, track, driver, args.laps, dt=args.dt_s)
    print(lap.summary())
    print(_balance_line(lap.balance))
    for k, (t, e) in enumerate(zip(lap.lap_times, lap.lap_energies), start=1):
        print(f"lap {k}: {t:.3f} s, {e / 1e3:.2f} kJ, {track.length / 1000 / (e / 3.6e6):.1f} km/kWh")
    if args.out:
        from racecar_sim_ros.plots.laps import plot_lap

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        names = list(lap.rows)
        np.savetxt(out / "lap.csv", np.column_stack([lap.rows[n] for n in names]), delimiter=",",
                   header=",".join(names), comments="", fmt="%.9g")
        plot_lap(lap, out / "lap.png")
        print(f"wrote {out / 'lap.csv'} and {out / 'lap.png'}")
    return 0 if lap.reached else 3


COMMANDS = [Command("lap", "laps of a track: time, energy per lap, plots; gear ratio and eco strategy",
                    add_arguments, run, description=__doc__)]
