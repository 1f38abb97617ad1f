"""One event vocabulary on the command line (issue 27): every command that takes an event takes
--speed-kmh / --distance-m / --duration-s, optimize too, and optimize's --task/--target is an
alias mapped to the same request; a bad event is one line with exit code 2."""
import pytest

from racecar_sim_ros.analysis.optimize import load_optimization_config
from racecar_sim_ros.cli.common import event_from_args
from racecar_sim_ros.cli.main import build_parser, main
from racecar_sim_ros.cli.optimize import request_from_args, task_target
from racecar_sim_ros.model import Event

EVENT_COMMANDS = ["simulate", "screen", "explain-a1", "optimize"]
#: the event options and the Event they spell
OPTIONS = [(["--speed-kmh", "40"], Event.speed_kmh(40.0)), (["--distance-m", "100"], Event.distance(100.0)),
           (["--duration-s", "5"], Event.duration(5.0))]


@pytest.mark.parametrize("command", EVENT_COMMANDS)
@pytest.mark.parametrize("options,event", OPTIONS)
def test_every_event_command_takes_the_same_options(command, options, event):
    assert event_from_args(build_parser().parse_args([command, *options])) == event


@pytest.mark.parametrize("options,alias", [
    ([], ["--task", "time_to_speed", "--target", "40km/h"]),
    (["--speed-kmh", "40"], ["--task", "time_to_speed", "--target", "40km/h"]),
    (["--speed-kmh", "40"], ["--target", "11.11111111111111"]),
    (["--distance-m", "100"], ["--task", "time_over_distance", "--target", "100m"]),
    (["--distance-m", "100"], ["--task", "time_over_distance", "--target", "0.1km"]),
    (["--task", "speed_at_distance", "--distance-m", "100"], ["--task", "speed_at_distance", "--target", "100m"]),
    (["--duration-s", "5"], ["--task", "speed_at_time", "--target", "5s"]),
])
def test_task_target_is_an_alias_of_the_event_options(options, alias):
    p = build_parser()
    a, b = p.parse_args(["optimize", *options]), p.parse_args(["optimize", *alias])
    assert task_target(a) == task_target(b)
    cfg = load_optimization_config(None)
    assert request_from_args(a, cfg) == request_from_args(b, cfg)


@pytest.mark.parametrize("command,tail", [
    (["optimize", "--speed-kmh", "-5"], "--speed-kmh = -5.0 km/h: allowed a finite number > 0 km/h"),
    (["simulate", "--duration-s", "4000"], "--duration-s = 4000.0 s (duration): allowed (0, 3600] s"),
    (["optimize", "--task", "time_to_speed", "--distance-m", "100"],
     "task = 'time_to_speed': it needs a speed event, the event given is a distance (100 m); allowed with it: "
     "time_over_distance, speed_at_distance"),
    (["optimize", "--distance-m", "100", "--target", "100m"],
     "--target '100m': the event is given twice; give --speed-kmh / --distance-m / --duration-s or --target, "
     "not both"),
    (["optimize", "--task", "time_to_speed", "--target", "100m"],
     "--target '100m': task time_to_speed needs a speed, not a distance"),
])
def test_a_bad_event_is_one_line_and_exit_2(command, tail, capsys):
    assert main([*command, "--no-progress"] if command[0] == "optimize" else command) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0] == f"racecar_sim {command[0]}: error: {tail}", lines
