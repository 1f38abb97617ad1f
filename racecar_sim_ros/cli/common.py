"""What every subcommand shares: the car (--car, --set), the event flags."""


def add_car_args(p):
    p.add_argument('--car', metavar='YAML', help='car file (default: the shipped Table 1 car, '
                   'config/default_car.yaml)')
    p.add_argument('--set', metavar='NAME=VALUE', action='append', default=[],
                   help='override a parameter in SI units, e.g. --set i12=3.8 --set m0=250 (repeatable)')


def load_car_args(args):
    from racecar_sim_ros.model import load_car
    from racecar_sim_ros.model.params import ParameterError
    car = load_car(args.car)
    changes = {}
    for item in args.set:
        name, sep, value = item.partition('=')
        if not sep:
            raise ParameterError(f'--set {item!r}: expected NAME=VALUE')
        try:
            changes[name.strip()] = float(value)
        except ValueError:
            raise ParameterError(f'--set {item!r}: value {value!r} is not a number') from None
    return car.with_params(**changes) if changes else car


def add_event_args(p, required=True):
    g = p.add_mutually_exclusive_group(required=required)
    g.add_argument('--speed-kmh', type=float, metavar='KMH', help='time to reach this speed from standstill')
    g.add_argument('--distance-m', type=float, metavar='M', help='time to cover this distance')
    g.add_argument('--duration-s', type=float, metavar='S', help='run for this long')
    p.add_argument('--t-max-s', type=float, default=120.0, help='give up after this simulated time (s)')


def event_from_args(args):
    from racecar_sim_ros.model import Event
    if args.speed_kmh is not None:
        return Event.speed_kmh(args.speed_kmh, t_max=args.t_max_s)
    if args.distance_m is not None:
        return Event.distance(args.distance_m, t_max=args.t_max_s)
    return Event.duration(args.duration_s)
