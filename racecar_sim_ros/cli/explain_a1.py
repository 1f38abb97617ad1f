"""``racecar_sim explain-a1``: the numbers of docs/table_a1.md.

For the inputs whose Table A1 value is more than 3x off the paper's (L_r, L_s, d, mu_bearing, w,
l_b, l_f, U_brush, J_f, eta): our A1 with both outputs (event_time, speed_at_t_star) beside the
published one, the model term that carries the input's influence, its time mean over the nominal
run against its reference, and the size the published A1 would require (size x published / ours).
The first line gives a t*/v at the event, the factor between the two outputs' A1.
"""
from __future__ import annotations

from racecar_sim_ros.cli.common import Command, add_car_args, add_event_args, add_step_arg, event_from_args, \
    load_car_args
from racecar_sim_ros.cli.screen import DEFAULT_KMH


def add_arguments(p) -> None:
    g = p.add_argument_group("car and task")
    add_car_args(g)
    add_event_args(g, required=False, default_kmh=DEFAULT_KMH)
    add_step_arg(g)


def run(args) -> int:
    from racecar_sim_ros.analysis.sensitivity.terms import explain_a1

    print(explain_a1(load_car_args(args), event_from_args(args, default_kmh=DEFAULT_KMH), dt=args.dt_s).text())
    return 0


COMMANDS = [Command("explain-a1", "the model term behind each input whose Table A1 value is >3x off the paper's, "
                    "its size and the size the paper's value requires", add_arguments, run, description=__doc__)]
