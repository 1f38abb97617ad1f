"""foxglove_bridge on a real graph: the suite (sim_node, filter_node, optimizer_node) as processes,
the bridge as a process, and a real WebSocket client (``websockets``) speaking the Foxglove
WebSocket protocol v1. The SDK accepts that protocol under its subprotocol name
``foxglove.sdk.v1`` (the same protocol as ``foxglove.websocket.v1``); the client offers both.

Checked: channel advertisements with the recorder's ros2msg schemas; the CDR payloads of velocity
and voltage_estimate are byte for byte what the nodes published (decoded with rclpy: equal);
/clock is the clients' time and the messages' log time; the gear-ratio service over WebSocket
answers what a direct ROS call answers; malformed frames, unknown channel and service ids and an
undecodable request get an error and the bridge keeps serving; a lap's latched track reaches a
viewer that connects later; the address warning; a busy port is a one-line start-up error.
"""
import asyncio
import json
import re
import signal
import socket
import struct
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import NodeProcess, RosGraph, installed_executable, require_rclpy

import websockets  # noqa: E402  (requirements.txt: a real client of the protocol)

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
BRIDGE = [Path(sys.executable), "-m", "racecar_sim_ros.nodes.foxglove_bridge"]
CLOCK_NS = 1_234_500_000_000  # a /clock time no other source has [ns]


def start_bridge(tmp_path, env, *args, name="bridge"):
    return NodeProcess(BRIDGE[0], [*BRIDGE[1:], *args], env, tmp_path / f"{name}.log")


def bridge_port(proc, timeout=60.0) -> int:
    assert proc.wait_for_output("serving ws://", timeout), proc.output()
    return int(re.search(r"serving ws://[^:]+:(\d+)", proc.output())[1])


class FoxgloveClient:
    """A WebSocket client of the Foxglove protocol on its own asyncio thread: every frame the
    server sends is kept (JSON ops parsed, binary frames as they came)."""

    def __init__(self, port: int):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.lock = threading.Lock()
        self.ops, self.frames = [], []
        async def connect():
            return await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None)
        self.ws = self._run(connect())
        self.reader = asyncio.run_coroutine_threadsafe(self._read(), self.loop)

    def _run(self, coro, timeout=30.0):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    async def _read(self):
        try:
            async for m in self.ws:
                with self.lock:
                    (self.ops.append(json.loads(m)) if isinstance(m, str) else self.frames.append(bytes(m)))
        except websockets.ConnectionClosed:
            pass

    def send(self, data) -> None:
        self._run(self.ws.send(data if isinstance(data, (bytes, str)) else json.dumps(data)))

    def close(self) -> None:
        try:
            self._run(self.ws.close(), 5.0)
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(5.0)

    # what came
    def op(self, name):
        with self.lock:
            return [o for o in self.ops if o["op"] == name]

    def channels(self) -> dict:
        out = {}
        for o in list(self.ops):
            if o["op"] == "advertise":
                out.update({c["topic"]: c for c in o["channels"]})
            elif o["op"] == "unadvertise":
                out = {t: c for t, c in out.items() if c["id"] not in o["channelIds"]}
        return out

    def services(self) -> dict:
        return {s["name"]: s for o in self.op("advertiseServices") for s in o["services"]}

    def messages(self, subscription_id: int) -> list[tuple[int, bytes]]:
        """(log time [ns], payload) of the message frames (opcode 1) of a subscription."""
        with self.lock:
            frames = list(self.frames)
        return [(struct.unpack_from("<Q", f, 5)[0], f[13:]) for f in frames
                if f[0] == 1 and struct.unpack_from("<I", f, 1)[0] == subscription_id]

    def times(self) -> list[int]:
        with self.lock:
            return [struct.unpack_from("<Q", f, 1)[0] for f in self.frames if f[0] == 2]

    def response(self, call_id: int):
        """(service id, encoding, payload) of a service-call response (opcode 3), or None."""
        with self.lock:
            frames = list(self.frames)
        for f in frames:
            if f[0] == 3:
                sid, cid, n = struct.unpack_from("<III", f, 1)
                if cid == call_id:
                    return sid, f[13:13 + n].decode(), f[13 + n:]
        return None

    def failure(self, call_id: int):
        return next((o for o in self.op("serviceCallFailure") if o["callId"] == call_id), None)


def service_call_frame(service_id: int, call_id: int, payload: bytes, encoding: bytes = b"cdr") -> bytes:
    return bytes([2]) + struct.pack("<III", service_id, call_id, len(encoding)) + encoding + payload


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """The suite's three nodes and the bridge (port 0: a free one), a probe node of the test on
    its own context, and one connected client."""
    import os

    rclpy = require_rclpy()
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    tmp = tmp_path_factory.mktemp("foxglove")
    env = dict(os.environ)
    procs = [NodeProcess(installed_executable("sim_node"), [
                 "--ros-args", "-p", "autostart:=false", "-p", "publish_clock:=false", "-p", "real_time_factor:=1.0",
                 "-p", "publish_rate_hz:=50.0"], env, tmp / "sim_node.log"),
             NodeProcess(installed_executable("filter_node"), ["--ros-args", "-p", "auto_rerun:=false"], env,
                         tmp / "filter_node.log"),
             NodeProcess(installed_executable("optimizer_node"), [], env, tmp / "optimizer_node.log")]
    bridge = start_bridge(tmp, env, "--port", "0")
    procs.append(bridge)
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    graph = RosGraph(context)
    client = None
    try:
        client = FoxgloveClient(bridge_port(bridge))
        yield graph, bridge, client
    finally:
        if client is not None:
            client.close()
        graph.close()
        rclpy.try_shutdown(context=context)
        for p in procs:
            p.close()


SUITE_TOPICS = {"/racecar/velocity": "geometry_msgs/msg/TwistStamped",
                "/racecar/odom": "nav_msgs/msg/Odometry", "/racecar/track": "nav_msgs/msg/Path",
                "/racecar/voltage_estimate": "racecar_sim_interfaces/msg/VoltageEstimate",
                "/racecar/state": "racecar_sim_interfaces/msg/VehicleState",
                "/racecar/sensitivity_report": "racecar_sim_interfaces/msg/SensitivityReport",
                "/racecar/filter/status": "diagnostic_msgs/msg/DiagnosticArray",
                "/racecar/optimizer/progress": "racecar_sim_interfaces/msg/OptimizerProgress",
                "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}


def test_advertises_the_suites_topics_with_the_recorders_schemas_and_the_services(live):
    from racecar_sim_ros.logs.mcap_io import ros2_schema_text

    graph, bridge, client = live
    assert graph.spin_until(lambda: set(SUITE_TOPICS) <= set(client.channels()), timeout=90), \
        (sorted(client.channels()), bridge.output()[-3000:])
    info = client.op("serverInfo")[0]
    assert {"services", "time"} <= set(info["capabilities"])
    for topic, type_name in SUITE_TOPICS.items():
        ch = client.channels()[topic]
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == ("cdr", "ros2msg", type_name)
        assert ch["schema"] == ros2_schema_text(type_name)  # the text the recorder writes into MCAP
    assert not [t for t in client.channels() if t in ("/rosout", "/parameter_events")]
    assert graph.spin_until(lambda: {"/racecar/optimize_gear_ratio", "/racecar/run_filter"} <= set(client.services()),
                            timeout=60), bridge.output()[-3000:]
    svc = client.services()["/racecar/optimize_gear_ratio"]
    assert svc["type"] == "racecar_sim_interfaces/srv/OptimizeGearRatio"
    assert svc["request"]["encoding"] == "cdr" and svc["request"]["schemaEncoding"] == "ros2msg"
    assert svc["request"]["schema"].splitlines()[2].startswith("string task")
    report = client.services()["/racecar/run_filter"]["response"]["schema"]
    assert "\nMSG: racecar_sim_interfaces/SensitivityReport\n" in report  # dependencies as in MCAP schemas

    # a topic that appears later is advertised as it appears, and unadvertised when its publisher goes
    from std_msgs.msg import String

    node = graph.node("foxglove_new_topic")
    pub = node.create_publisher(String, "/racecar/pit_note", 10)
    assert graph.spin_until(lambda: "/racecar/pit_note" in client.channels(), timeout=30), bridge.output()[-2000:]
    assert client.channels()["/racecar/pit_note"]["schema"] == ros2_schema_text("std_msgs/msg/String")
    node.destroy_publisher(pub)
    assert graph.spin_until(lambda: "/racecar/pit_note" not in client.channels(), timeout=30), bridge.output()[-2000:]


def _bridge_status(msgs):
    """The bridge's latest status values (key -> value) among DiagnosticArrays received."""
    for arr in reversed(msgs):
        for st in arr.status:
            if st.name == "racecar_sim: /racecar/foxglove_bridge":
                return {kv.key: kv.value for kv in st.values}
    return {}


def test_forwards_the_published_cdr_unchanged_stamped_with_clock(live):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TwistStamped
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import BatteryState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from racecar_sim_interfaces.msg import VoltageEstimate
    from racecar_sim_ros.logs import topics
    from racecar_sim_ros.logs.stamps import ns_to_stamp
    from racecar_sim_ros.nodes.infra.qos import qos, qos_for

    graph, bridge, client = live
    node = graph.node("foxglove_test_probe")
    direct = {"/racecar/velocity": [], "/racecar/voltage_estimate": []}
    matched = {t: 0 for t in direct}
    for topic, cls in (("/racecar/velocity", TwistStamped), ("/racecar/voltage_estimate", VoltageEstimate)):
        def on_matched(info, t=topic):
            matched[t] = info.current_count
        node.create_subscription(cls, topic, direct[topic].append, qos_for(topics.VELOCITY), raw=True,
                                 event_callbacks=SubscriptionEventCallbacks(matched=on_matched))
    diags, results = [], []
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, qos(topics.Delivery(depth=1000)))
    node.create_subscription(String, "/racecar/run_result", results.append, qos_for(topics.RUN_RESULT))
    clock = node.create_publisher(Clock, "/clock", qos_for(topics.CLOCK))
    battery = node.create_publisher(BatteryState, "/racecar/battery", qos_for(topics.BATTERY))

    # /clock: the clients' time becomes it, and it is the log time of what is forwarded
    tick = Clock()
    ns_to_stamp(CLOCK_NS, tick.clock)
    assert graph.spin_until(lambda: clock.publish(tick) or CLOCK_NS in client.times(), timeout=30), client.times()[-5:]

    # subscribe once the bridge's status lists the channels: foxglove-sdk 0.30.3 answers a subscription
    # sent within milliseconds of a channel's advertisement with "Unknown channel ID" (its own race)
    assert graph.spin_until(lambda: set(direct) <= set(client.channels()) and all(
        f"{t}.ws_subscriptions" in _bridge_status(diags) for t in direct), timeout=90), bridge.output()[-3000:]
    ids = {topic: k for k, topic in enumerate(direct, start=1)}
    client.send({"op": "subscribe", "subscriptions": [{"id": ids[t], "channelId": client.channels()[t]["id"]}
                                                      for t in direct]})

    # the event to start on: the bridge reports both WebSocket subscriptions and its matched
    # publishers, and this test's own subscriptions matched the publishers
    def ready():  # ... and filter_node's subscription matched this test's battery publisher (writer side)
        s = _bridge_status(diags)
        return battery.get_subscription_count() >= 1 and all(
            matched[t] >= 1 and int(s.get(f"{t}.ws_subscriptions", 0)) >= 1
            and int(s.get(f"{t}.publishers_matched", 0)) >= 1 for t in direct)
    assert graph.spin_until(ready, timeout=60), (_bridge_status(diags), matched)

    # voltage: a logged battery stream makes filter_node publish estimates (one per 10 ms of log time)
    for k in range(300):
        m = BatteryState(voltage=46.0)
        ns_to_stamp(10_000_000_000 + k * 1_000_000, m.header.stamp)
        battery.publish(m)
    # velocity: one run of sim_node (real time, 50 Hz)
    start = graph.call(node.create_client(Trigger, "/racecar/sim_node/start"), Trigger.Request(), timeout=30)
    assert start.success, start.message

    def samples():  # what sim_node publishes per topic in this run (its run_result, sent at the start)
        return json.loads(results[-1].data)["samples"] if results else -1

    def everything_in():
        last = direct["/racecar/voltage_estimate"][-1:]
        return (len(direct["/racecar/velocity"]) == samples()
                and last and deserialize_message(last[0], VoltageEstimate).samples_accepted >= 280
                and all(len(client.messages(ids[t])) >= len(direct[t]) for t in direct))
    assert graph.spin_until(everything_in, timeout=90), \
        ({t: (len(direct[t]), len(client.messages(ids[t]))) for t in direct}, samples())
    for topic, cls in (("/racecar/velocity", TwistStamped), ("/racecar/voltage_estimate", VoltageEstimate)):
        got = client.messages(ids[topic])
        assert [payload for _, payload in got] == list(direct[topic])  # byte for byte, in order, none lost
        assert [deserialize_message(p, cls) for _, p in got] == [deserialize_message(p, cls) for p in direct[topic]]
        assert {t for t, _ in got} == {CLOCK_NS}  # logged at the /clock time
    estimates = [deserialize_message(p, VoltageEstimate) for _, p in client.messages(ids["/racecar/voltage_estimate"])]
    assert estimates[-1].voltage == pytest.approx(46.0, abs=1e-6) and estimates[-1].samples_accepted >= 280
    n = len(direct["/racecar/velocity"])  # the bridge's status counts them too (it follows within a second)
    assert graph.spin_until(lambda: int(_bridge_status(diags).get("/racecar/velocity.forwarded", 0)) >= n
                            and _bridge_status(diags).get("/racecar/velocity.not_forwarded") == "0", timeout=30), \
        _bridge_status(diags)  # sim_node's delivery report says what it published: all of it forwarded
    assert _bridge_status(diags)["time_source"] == "/clock"


def test_gear_ratio_service_over_websocket_answers_what_ros_answers(live):
    from rclpy.serialization import deserialize_message, serialize_message

    from racecar_sim_interfaces.srv import OptimizeGearRatio

    graph, bridge, client = live
    node = graph.node("foxglove_service_probe")
    ros = node.create_client(OptimizeGearRatio, "/racecar/optimize_gear_ratio")
    name = "/racecar/optimize_gear_ratio"
    assert graph.spin_until(lambda: name in client.services(), timeout=60), bridge.output()[-3000:]
    sid = client.services()[name]["id"]
    requests = {11: OptimizeGearRatio.Request(task="time_to_speed", target=40 / 3.6, lower=3.0, upper=5.0,
                                              method="exact"),
                12: OptimizeGearRatio.Request(task="time_to_speed", target=40 / 3.6, lower=5.0, upper=3.0)}  # refused
    for call_id, req in requests.items():
        client.send(service_call_frame(sid, call_id, serialize_message(req)))
        assert graph.spin_until(lambda: client.response(call_id) or client.failure(call_id), timeout=120)
        assert client.failure(call_id) is None, client.failure(call_id)
        got_sid, encoding, payload = client.response(call_id)
        assert (got_sid, encoding) == (sid, "cdr")
        over_ws = deserialize_message(payload, OptimizeGearRatio.Response)
        direct = graph.call(ros, req, timeout=120)
        for f in OptimizeGearRatio.Response.get_fields_and_field_types():
            if f == "wall_time":  # measured, differs between two calls
                continue
            a, b = getattr(over_ws, f), getattr(direct, f)
            if f == "message":  # it quotes the wall time too
                a, b = (re.sub(r"\d+\.\d+ s\)", "T s)", x) for x in (a, b))
            assert a == b or (a != a and b != b), (f, a, b, over_ws.message)  # (nan == nan)
    assert requests and client.response(11) is not None
    assert deserialize_message(client.response(11)[2], OptimizeGearRatio.Response).success
    refused = deserialize_message(client.response(12)[2], OptimizeGearRatio.Response)
    assert not refused.success and refused.message  # a refusal is an answer, not a failure


def test_bad_input_gets_an_error_and_the_bridge_keeps_serving(live):
    from rclpy.serialization import deserialize_message, serialize_message

    from racecar_sim_interfaces.srv import OptimizeGearRatio

    graph, bridge, client = live
    name = "/racecar/optimize_gear_ratio"
    assert graph.spin_until(lambda: name in client.services() and "/diagnostics" in client.channels(), timeout=60)
    sid = client.services()[name]["id"]
    bad = FoxgloveClient(bridge_port(bridge))
    try:
        n_status = len(bad.op("status"))
        bad.send("this is not JSON {")
        bad.send(b"\x99 no such opcode")
        bad.send({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 987654}]})
        bad.send({"op": "subscribe", "subscriptions": "not a list"})
        bad.send(b"\x02\x00")  # a service call frame cut short
        assert graph.spin_until(lambda: len(bad.op("status")) >= n_status + 5, timeout=30), bad.op("status")
        errors = bad.op("status")[n_status:]
        assert all(s["level"] == 2 for s in errors), errors
        assert any("987654" in s["message"] for s in errors), errors
        bad.send(service_call_frame(sid, 21, b"\x00\x01\x00\x00\xff\xff\xff\x7f"))  # a string longer than the frame
        bad.send(service_call_frame(sid, 22, b""))
        bad.send(service_call_frame(sid + 1000, 23, b""))
        bad.send(service_call_frame(sid, 24, b"{}", encoding=b"json"))
        assert graph.spin_until(lambda: all(bad.failure(c) for c in (21, 22, 23, 24)), timeout=30), bad.op("serviceCallFailure")
        for c in (21, 22):
            assert "does not decode as racecar_sim_interfaces/srv/OptimizeGearRatio_Request" in bad.failure(c)["message"]
        assert bad.response(21) is None and bad.response(22) is None
        # the same client, another client: still served (a topic and a service)
        req = OptimizeGearRatio.Request(task="time_to_speed", target=40 / 3.6, lower=3.0, upper=5.0)
        bad.send(service_call_frame(sid, 25, serialize_message(req)))
        assert graph.spin_until(lambda: bad.response(25), timeout=120), bad.op("serviceCallFailure")
        assert deserialize_message(bad.response(25)[2], OptimizeGearRatio.Response).success
        channel = bad.channels()["/diagnostics"]["id"]
        bad.send({"op": "subscribe", "subscriptions": [{"id": 5, "channelId": channel}]})
        client.send({"op": "subscribe", "subscriptions": [{"id": 99, "channelId": channel}]})
        assert graph.spin_until(lambda: bad.messages(5) and client.messages(99), timeout=30)
        assert bridge.proc.poll() is None
        assert "failed: /racecar/optimize_gear_ratio: the request" in bridge.output()  # logged, one line each
    finally:
        bad.close()


def test_a_laps_track_reaches_a_viewer_that_connects_after_the_run_started(live):
    from nav_msgs.msg import Path as PathMsg
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from std_srvs.srv import Trigger

    from racecar_sim_ros.model.track import load_track

    graph, bridge, client = live
    node = graph.node("foxglove_lap_probe")
    set_parameters = node.create_client(SetParameters, "/racecar/sim_node/set_parameters")

    def set_(**values):
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        res = graph.call(set_parameters, req, timeout=60)
        assert all(r.successful for r in res.results), res.results
    set_(track="oval", real_time_factor=0.0)
    try:
        start = graph.call(node.create_client(Trigger, "/racecar/sim_node/start"), Trigger.Request(), timeout=60)
        assert start.success and start.message.startswith("oval"), start.message
    finally:
        set_(track="", real_time_factor=1.0)  # the fixture's sim_node as it was
    viewer = FoxgloveClient(bridge_port(bridge))  # a viewer that comes late: the track is latched
    try:
        assert graph.spin_until(lambda: "/racecar/track" in viewer.channels(), timeout=60), bridge.output()[-2000:]
        channel = viewer.channels()["/racecar/track"]["id"]
        viewer.send({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channel}]})
        assert graph.spin_until(lambda: viewer.messages(7), timeout=60), (viewer.op("status"), bridge.output()[-2000:])
        path = deserialize_message(viewer.messages(7)[0][1], PathMsg)
        track = load_track("oval")
        x, y, _ = track.plan()
        assert path.header.frame_id == "track" and len(path.poses) == track.s.size
        assert [p.pose.position.x for p in path.poses] == x.tolist()
        assert [p.pose.position.y for p in path.poses] == y.tolist()
    finally:
        viewer.close()


def test_address_warning_and_a_busy_port(tmp_path, ros_env):
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen(1)
    port = taken.getsockname()[1]
    busy = start_bridge(tmp_path, ros_env, "--port", str(port), name="busy")
    everyone = start_bridge(tmp_path, ros_env, "--address", "0.0.0.0", "--port", "0", "--topics", "nothing",
                            "--ros-args", "-r", "__node:=foxglove_bridge_all", name="all")
    try:
        assert busy.proc.wait(60) == 1
        lines = [ln for ln in busy.output().splitlines() if ln.strip()]
        assert lines[-1] == (f"foxglove_bridge: error: cannot serve on ws://127.0.0.1:{port} (parameters address, "
                             "port): Failed to bind port: Address already in use (os error 98)"), busy.output()
        assert "Traceback" not in busy.output()
        assert everyone.wait_for_output("anyone on the network", 60), everyone.output()
        text = everyone.output()
        assert "listening on all network interfaces" in text and "/racecar/optimize_gear_ratio" in text
        assert everyone.stop(signal.SIGINT) == 0
    finally:
        taken.close()
        busy.close()
        everyone.close()
