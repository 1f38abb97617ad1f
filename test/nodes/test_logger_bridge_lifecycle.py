"""logger_bridge as a managed node, driven through its lifecycle services exactly as
`ros2 lifecycle set/get/list` drive it (ChangeState by label and by id, GetState,
GetAvailableTransitions): configure opens the source, activate starts publishing, deactivate stops
it (rows written meanwhile follow on the next activate, none lost or repeated), cleanup releases the
source, a bad parameter fails configure with the reason, parameters change only while
unconfigured (`ros2 param set` is refused with the reason otherwise). The installed executable
runs the same with autostart and stops cleanly on SIGINT."""
import signal

import pytest

from conftest import require_rclpy

require_rclpy()

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.srv import GetAvailableTransitions  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from logger_bridge_helpers import BRIDGE, NS, Lifecycle, collect, collect_status, stamp_ns, status_values  # noqa: E402
from racecar_sim_ros.nodes.logger_bridge import LoggerBridge  # noqa: E402

pytestmark = pytest.mark.timeout(600)  # a failure bound only
CAR2 = "/car2"  # the executable runs in its own namespace (the in-process bridges above may linger on the graph)


def _rows(path, ks, header=False):
    with open(path, "a") as f:
        if header:
            f.write("t,u_batt\n")
        for k in ks:
            f.write(f"{k * 0.5},{40.0 + k}\n")


def _string_param(name, value):
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))


def _fresh_status(ros_graph, status, n=3):
    """Wait for n more status messages (the bridge publishes one per status_period_s)."""
    k = len(status)
    assert ros_graph.spin_until(lambda: len(status) >= k + n, timeout=120)
    return status_values(status[-1])


def test_lifecycle_transitions_from_ros2_lifecycle_set(ros_graph, tmp_path):
    path = tmp_path / "log.csv"
    _rows(path, range(10), header=True)
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter("source", value="file"), Parameter("file.path", value=str(path)),
        Parameter("status_period_s", value=0.1)]))
    probe = ros_graph.node("life_probe", namespace=NS)
    battery = collect(probe, BatteryState, "battery")
    status = collect_status(probe)
    life = Lifecycle(ros_graph, probe)
    setp = probe.create_client(SetParameters, f"{BRIDGE}/set_parameters")
    listing = probe.create_client(GetAvailableTransitions, f"{BRIDGE}/get_available_transitions")

    assert life.state() == "unconfigured"
    listed = ros_graph.call(listing, GetAvailableTransitions.Request()).available_transitions
    labels = {t.transition.label for t in listed}
    assert {"configure", "shutdown"} <= labels  # `ros2 lifecycle list`

    assert life.set("configure", by_id=True) and life.state() == "inactive"
    s = _fresh_status(ros_graph, status)
    assert s["state"] == "inactive" and s["state_id"] == "2" and s["published"] == "0" and s["following"] == "True"
    assert bridge.count_publishers(f"{NS}/battery") == 1 and not battery  # configured: open, not publishing

    # parameters are read at configure: refused now, with the reason (what `ros2 param set` prints)
    res = ros_graph.call(setp, SetParameters.Request(parameters=[_string_param("file.path", "/tmp/other.csv")]))
    assert not res.results[0].successful and "cleanup first" in res.results[0].reason

    assert ros_graph.spin_until(lambda: bridge.pub_battery.get_subscription_count() >= 1, timeout=180)
    assert life.set("activate") and life.state() == "active"
    assert ros_graph.spin_until(lambda: len(battery) >= 10, timeout=120)
    assert [stamp_ns(m) for m in battery] == [k * 500_000_000 for k in range(10)]

    assert life.set("deactivate") and life.state() == "inactive"
    _rows(path, range(10, 20))  # the logger goes on while the bridge is inactive
    s = _fresh_status(ros_graph, status)
    assert s["state"] == "inactive" and s["published"] == "10" and len(battery) == 10
    assert life.set("activate")  # the rows written meanwhile follow, once each
    assert ros_graph.spin_until(lambda: len(battery) >= 20, timeout=120)
    assert [m.voltage for m in battery] == [40.0 + k for k in range(20)]

    assert life.set("deactivate") and life.set("cleanup") and life.state() == "unconfigured"
    assert bridge.source is None and bridge.pub_battery is None
    assert ros_graph.spin_until(lambda: probe.count_publishers(f"{NS}/battery") == 0, timeout=180)
    res = ros_graph.call(setp, SetParameters.Request(parameters=[_string_param("file.voltage_column", "u_batt")]))
    assert res.results[0].successful  # unconfigured: parameters may change
    assert life.set("configure") and life.set("cleanup")
    assert not life.set("activate")  # not a transition of 'unconfigured'
    assert life.set("shutdown") and life.state() == "finalized"


@pytest.mark.parametrize("params, reason", [
    ({"source": "serial"}, "parameter source = 'serial': allowed: nidaqmx, can, file"),
    ({"source": "nidaqmx", "nidaqmx.rate_hz": 60000.0},
     "parameter nidaqmx.rate_hz = 60000.0: must be a finite number in (0, 50000]"),
    ({"source": "nidaqmx", "nidaqmx.terminal_config": "SINGLE"},
     "parameter nidaqmx.terminal_config = 'SINGLE': allowed: DEFAULT, RSE, NRSE, DIFF, PSEUDO_DIFF"),
    ({"source": "can", "can.interface": "virtual", "can.dbc_file": "/nonexistent.dbc", "can.message": "BMS_Pack",
      "can.voltage_signal": "PackVoltage"}, "parameter can.dbc_file = '/nonexistent.dbc': no such file"),
    ({"source": "can", "can.dbc_file": "x.dbc"}, "parameter can.message = '': must name the DBC message"),
    ({"source": "file", "file.path": "log.csv", "file.voltage_unit": "kV"},
     "voltage_unit: unknown voltage unit 'kV'; allowed: V, mV"),
    ({"source": "file", "file.path": "log.csv", "file.time_column": "Zeit"},
     "time column 'Zeit' not found; columns found: 't', 'u_batt'"),
    ({"source": "file", "file.path": "log.csv", "high_rate_hz": -1.0},
     "parameter high_rate_hz = -1.0: must be a finite number > 0"),
])
def test_bad_parameter_fails_configure_with_the_reason(ros_graph, tmp_path, params, reason):
    path = tmp_path / "log.csv"
    _rows(path, range(3), header=True)
    params = {k: (str(tmp_path / v) if k == "file.path" else v) for k, v in params.items()}
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()]))
    probe = ros_graph.node("bad_probe", namespace=NS)
    status = collect_status(probe)
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure") is False  # `ros2 lifecycle set` prints "Transitioning failed"
    assert life.state() == "unconfigured" and bridge.source is None
    assert ros_graph.spin_until(lambda: status and status_values(status[-1])["last_error"], timeout=180)
    s = status_values(status[-1])
    print(s["last_error"])
    assert s["last_error"].startswith("configure failed: ") and reason in s["last_error"]
    assert "\n" not in s["last_error"] and s["_level"] == 1 and reason in s["_message"]


def test_installed_executable_autostarts_and_stops_on_sigint(ros_graph, node_process, tmp_path):
    """`logger_bridge --ros-args -r __ns:=/car2 -p autostart:=true`: relative names land in /car2."""
    path = tmp_path / "log.csv"
    _rows(path, range(5), header=True)
    probe = ros_graph.node("exe_probe", namespace=CAR2)
    battery = collect(probe, BatteryState, "battery")
    proc = node_process("logger_bridge", "--ros-args", "-r", f"__ns:={CAR2}", "-p", "source:=file",
                        "-p", f"file.path:={path}", "-p", "autostart:=true")
    assert proc.wait_for_output("active: reading source file", timeout=180), proc.output()
    # the writer's side of the match (a reader sees the writer first): the bridge's delivery report
    diag = collect(probe, DiagnosticArray, "/diagnostics")

    def matched():
        return any(kv.key == f"{CAR2}/battery.subscribers" and int(kv.value) >= 1
                   for a in diag for st in a.status for kv in st.values)

    assert ros_graph.spin_until(matched, timeout=120), proc.output()
    _rows(path, range(5, 8))  # rows 0..4 may have gone out before the probe matched; these follow
    assert ros_graph.spin_until(lambda: battery and stamp_ns(battery[-1]) == 7 * 500_000_000, timeout=120), \
        proc.output()
    assert [stamp_ns(m) for m in battery][-3:] == [k * 500_000_000 for k in (5, 6, 7)]
    assert proc.stop(signal.SIGINT) == 0
    out = proc.output()
    assert "Traceback" not in out and "shutting down" in out
