"""One event vocabulary (issue 27, model/events.py): the same event spelled as options and
parameters (speed_kmh / distance_m / duration_s), as an optimiser task with its SI target (the
service's task/target) or as an Event is one Event; a bad one is one line naming the field, the
value and what is allowed, from the one set of checks Task and Event share."""
import pytest

from racecar_sim_ros.analysis.optimize import OptimizationError, Task, make_task
from racecar_sim_ros.model import Event
from racecar_sim_ros.model.errors import RacecarError
from racecar_sim_ros.model.events import SimulationError, event_task, spelled_event, task_event

#: (the spelled options, the task and SI target, the Event)
SAME = [
    (dict(speed_kmh=40.0), ("time_to_speed", 40.0 / 3.6), Event("speed", 40.0 / 3.6)),
    (dict(distance_m=100.0), ("time_over_distance", 100.0), Event("distance", 100.0)),
    (dict(duration_s=5.0), ("speed_at_time", 5.0), Event("duration", 5.0)),
]


@pytest.mark.parametrize("spelled,task,event", SAME)
def test_each_spelling_is_the_same_event(spelled, task, event):
    assert spelled_event(**spelled) == event
    assert task_event(*task) == event == Task(*task).event() == make_task(*task).event()
    assert event_task(event) == task
    name, value = event.spelled
    assert spelled_event(**{name: value}) == event


def test_a_task_of_another_objective_keeps_the_event():
    assert Task("speed_at_distance", 100.0).event() == spelled_event(distance_m=100.0)
    assert event_task(Event.distance(100.0), "speed_at_distance") == ("speed_at_distance", 100.0)
    with pytest.raises(SimulationError) as e:
        event_task(Event.distance(100.0), "time_to_speed")
    assert str(e.value) == ("task = 'time_to_speed': it needs a speed event, the event given is a distance "
                            "(100 m); allowed with it: time_over_distance, speed_at_distance")


@pytest.mark.parametrize("call,error,line", [
    (lambda: spelled_event(speed_kmh=-5.0, prefix="--"), SimulationError,
     "--speed-kmh = -5.0 km/h: allowed a finite number > 0 km/h"),
    (lambda: spelled_event(distance_m=float("nan"), prefix="event."), RacecarError,
     "event.distance_m = nan m: allowed a finite number > 0 m"),
    (lambda: spelled_event(duration_s=4000.0, prefix="event."), SimulationError,
     "event.duration_s = 4000.0 s (duration): allowed (0, 3600] s"),
    (lambda: spelled_event(distance_m=100.0, t_max_s=0.0, prefix="--"), SimulationError,
     "--t-max-s = 0.0 s: allowed (0, 3600] s"),
    (lambda: spelled_event(speed_kmh=40.0, distance_m=100.0, prefix="--"), SimulationError,
     "event: --speed-kmh, --distance-m given; allowed exactly one of --speed-kmh, --distance-m, --duration-s"),
    (lambda: Event("lap", 1.0), SimulationError, "event kind 'lap' unknown; allowed: speed, distance, duration"),
    (lambda: Event("speed", -1.0), SimulationError, "event target = -1.0 m/s (speed): allowed a finite number > 0 m/s"),
    (lambda: Task("time_to_speed", -1.0), OptimizationError,
     "target = -1.0 m/s (task time_to_speed): allowed a finite number > 0 m/s"),
    (lambda: Task("speed_at_time", 4000.0), OptimizationError,
     "target = 4000.0 s (task speed_at_time): allowed (0, 3600] s"),
    (lambda: Task("time_to_speed", 10.0, t_max=0.0), OptimizationError, "t_max = 0.0 s: allowed (0, 3600] s"),
    (lambda: Event("speed", True), SimulationError, "event target = True m/s (speed): allowed a finite number > 0 m/s"),
    (lambda: Task("time_to_speed", 10.0, t_max=True), OptimizationError, "t_max = True s: allowed (0, 3600] s"),
    (lambda: make_task("fastest"), OptimizationError,
     "task 'fastest' unknown; allowed: time_to_speed, time_over_distance, speed_at_distance, speed_at_time"),
])
def test_a_bad_event_is_one_line_naming_field_value_and_allowed(call, error, line):
    with pytest.raises(error) as e:
        call()
    assert str(e.value) == line
