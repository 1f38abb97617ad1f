"""When a collected estimate series may drive the model (measured.supply_rules): no ROS."""
import numpy as np

from racecar_sim_ros.measured.supply_rules import held_after, series_refusal
from racecar_sim_ros.model.sim import MeasuredVoltage


def _series(seconds: float) -> MeasuredVoltage:
    t = np.linspace(0.0, seconds, 20)
    return MeasuredVoltage(t, np.full_like(t, 46.0), 0.05)


def test_two_publishers_come_before_holes_and_a_whole_one_stream_series_is_used():
    two = "two publishers of source 'battery'"
    holes = "x: received 2 of 4 published; missing 2 after number 6 (numbers 7..8)"
    assert series_refusal(two, holes, "answered from") == f"use_measured_voltage: {two}"
    assert series_refusal(None, holes, "run on") == f"use_measured_voltage: not run on a series with holes: {holes}"
    assert series_refusal(None, None, "run on") == ""


def test_a_run_longer_than_the_series_names_both_lengths_and_none_or_a_long_one_says_nothing():
    why = held_after(_series(1.95), 4.6)
    assert why == "the measured voltage covers 1.95 s of the 4.60 s run: its last value was held for the rest"
    assert held_after(_series(4.6), 4.6) == "" and held_after(None, 4.6) == ""
