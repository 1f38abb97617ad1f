"""When the measured voltage reruns the filtering process (measured.rerun.RerunRule): no ROS."""
import math

from racecar_sim_ros.measured.rerun import RerunRule

RULE = RerunRule(threshold_v=0.5, min_series_s=0.5, min_period_s=2.0)


def test_a_first_series_long_enough_reruns_a_shorter_one_waits():
    assert RULE.due(series_s=0.6, mean_v=46.0)
    assert not RULE.due(series_s=0.4, mean_v=46.0)


def test_the_voltage_must_move_beyond_the_threshold_from_the_report_or_the_running_measured_screen():
    assert not RULE.due(1.0, 46.4, report_voltage_v=46.0)
    assert RULE.due(1.0, 46.6, report_voltage_v=46.0)
    assert RULE.due(1.0, 45.4, report_voltage_v=46.0)
    # a running measured screen is the reference, not the older report
    assert not RULE.due(1.0, 44.1, running="auto", running_voltage_v=44.0, report_voltage_v=46.0)
    assert RULE.due(1.0, 44.6, running="auto", running_voltage_v=44.0, report_voltage_v=46.0)
    # a running Table 1 screen (no measured voltage): the report is the reference
    assert not RULE.due(1.0, 46.1, running="auto", running_voltage_v=math.nan, report_voltage_v=46.0)


def test_a_request_or_the_start_up_report_is_waited_for_an_automatic_one_is_superseded():
    assert not RULE.due(1.0, 40.0, running="request", report_voltage_v=46.0)
    assert not RULE.due(1.0, 40.0, running="start")
    assert RULE.due(1.0, 40.0, running="auto", running_voltage_v=46.0)


def test_at_most_one_automatic_rerun_per_min_period():
    assert not RULE.due(1.0, 40.0, report_voltage_v=46.0, since_last_s=1.9)
    assert RULE.due(1.0, 40.0, report_voltage_v=46.0, since_last_s=2.0)
