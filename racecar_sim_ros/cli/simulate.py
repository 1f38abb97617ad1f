"""``racecar_sim simulate``: one run of an event: summary, energy balance, CSV and PNG with --out.

Exit codes: 0 the event's target reached, 3 not reached (t_max or a stop), 2 bad input.
"""
from __future__ import annotations

from racecar_sim_ros.cli.common import Command, add_car_args, add_event_args, add_step_arg, event_from_args, \
    load_car_args


def add_arguments(p) -> None:
    add_car_args(p)
    add_event_args(p)
    add_step_arg(p)
    p.add_argument('--record-dt-s', type=float, default=0.01, metavar='S', help='output interval, s (default 0.01)')
    p.add_argument('--out', metavar='DIR', help='write run.csv and run.png here')


def _energy_line(b: dict) -> str:
    """The energy balance of :func:`model.energy_balance` as one line in kJ."""
    return ('energy [kJ]: supply {:.2f} = kinetic {:.2f} + rotational {:.2f} + losses {:.2f} '
            '(ohmic {:.2f}, brush {:.2f}, rotor friction {:.2f}, chain {:.2f}, rolling {:.2f}, '
            'bearing {:.3f}, air {:.2f}, slip {:.2f}); balance error {:.1e}'.format(
                b['supply'] / 1e3, b['kinetic'] / 1e3, b['rotational'] / 1e3,
                (b['sum'] - b['kinetic'] - b['rotational'] - b['magnetic']) / 1e3, b['E_ohmic'] / 1e3,
                b['E_brush'] / 1e3, b['E_res'] / 1e3, b['E_chain'] / 1e3, b['E_roll'] / 1e3,
                b['E_bear'] / 1e3, b['E_air'] / 1e3, b['E_slip'] / 1e3, b['relative_error']))


def run(args) -> int:
    from pathlib import Path

    from racecar_sim_ros.model import energy_balance, simulate
    from racecar_sim_ros.plots.run import plot_run

    car = load_car_args(args)
    r = simulate(car.params, event_from_args(args), dt=args.dt_s, record_dt=args.record_dt_s)
    print(r.summary())
    print(_energy_line(energy_balance(r, car.params)))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        r.to_csv(out / 'run.csv')
        plot_run(r, out / 'run.png', title=f'{car.name}, i12 = {car.params.i12:g}: {r.summary().split(";")[0]}')
        print(f'wrote {out / "run.csv"} and {out / "run.png"}')
    return 0 if r.reached else 3


COMMANDS = [Command('simulate', 'simulate one run of an event (CSV + PNG with --out)', add_arguments, run,
                    description=__doc__)]
