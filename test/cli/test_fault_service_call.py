"""Fault corpus (issue 16): a gear-ratio request from the command line whose field values the
message type cannot hold is refused before anything is sent (never wrapped, never coerced)."""
import pytest

from conftest import require_rclpy

require_rclpy()

from racecar_sim_interfaces.srv import OptimizeGearRatio  # noqa: E402

from racecar_sim_ros.model.errors import RacecarError  # noqa: E402
from racecar_sim_ros.nodes.infra.service_call import build_request  # noqa: E402

SRV = "racecar_sim_interfaces/srv/OptimizeGearRatio"

CASES = [  # (request YAML, fragment of the one-line error)
    ("{z2_max: 100000}", "z2_max = 100000: outside the range of uint16, [0, 65535]"),
    ("{z1_min: -1}", "z1_min = -1: outside the range of uint16"),
    ("{z1_min: 11.5}", "z1_min = 11.5: uint16 needs a whole number"),
    ("{seed: 5000000000}", "seed = 5000000000: outside the range of uint32"),
    ("{use_measured_voltage: 1}", "use_measured_voltage = 1: boolean needs true or false"),
    ("{use_measured_voltage: 'false'}", "boolean needs true or false"),
    ("{target: fast}", "target = 'fast': double needs a number"),
    ("{task: [1, 2]}", "task = [1, 2]: string needs text"),
    ("{no_such: 1}", "request field 'no_such' unknown"),
    ("[1, 2]", "expected a YAML mapping"),
    ("{a: ", "not YAML"),
]


@pytest.mark.parametrize("text,fragment", CASES)
def test_bad_field_values_are_refused_with_the_field_and_its_range(text, fragment):
    with pytest.raises(RacecarError, match=None) as e:
        build_request(OptimizeGearRatio, text)
    assert fragment in str(e.value)


def test_values_the_type_holds_pass_unchanged():
    req = build_request(OptimizeGearRatio, "{task: time_to_speed, target: 11.1111, z2_max: 65535, seed: 7, "
                                           "use_measured_voltage: true, lower: 3}")
    assert (req.z2_max, req.seed, req.use_measured_voltage, req.lower) == (65535, 7, True, 3.0)


def test_the_command_line_refuses_before_calling_any_node(capsys):
    """No node serves the name used here: the refusal comes before any waiting (exit 2, one line)."""
    from racecar_sim_ros.cli.main import main

    rc = main(["service-call", "/no_such_node/optimize_gear_ratio", SRV, "{z2_max: 100000}", "--timeout-s", "30"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "z2_max = 100000" in err[0] and "Traceback" not in err[0]
