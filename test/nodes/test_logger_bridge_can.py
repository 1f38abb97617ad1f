"""logger_bridge, source `can`: python-can's virtual bus, the DBC shipped in test/data/bms.dbc,
a live filter_node in the same graph. BMS_Pack frames at 100 Hz (pack voltage and current) with
unknown, malformed, other-message, error and remote frames mixed in: every frame is accounted for,
the stamps are the message's cycle (start + k / 100 Hz), the estimate follows the voltage."""
import os
import threading
import time

import numpy as np
import pytest

from conftest import REPO_ROOT, require_rclpy

require_rclpy()

import can  # noqa: E402
import cantools  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import BatteryState  # noqa: E402

from logger_bridge_helpers import NS, Lifecycle, collect, collect_status, stamp_ns, status_values  # noqa: E402
from racecar_sim_interfaces.msg import VoltageEstimate  # noqa: E402
from racecar_sim_ros.logs.sources import FRAME_KINDS, CanConfig, CanSource, SourceError  # noqa: E402
from racecar_sim_ros.nodes.filter_node import FilterNode  # noqa: E402
from racecar_sim_ros.nodes.logger_bridge import LoggerBridge  # noqa: E402

pytestmark = pytest.mark.timeout(600)  # a failure bound only
DBC = REPO_ROOT / "test" / "data" / "bms.dbc"
N_SLOTS = 300  # BMS_Pack cycles sent (3 s at 100 Hz)
STEP_AT = 150  # the pack voltage steps from 48 V to 44 V at this cycle
MALFORMED = {40, 90, 200}  # BMS_Pack cycles sent with 3 data bytes instead of 8


def _can_params(channel, **extra):
    p = {"source": "can", "can.interface": "virtual", "can.channel": channel, "can.dbc_file": str(DBC),
         "can.message": "BMS_Pack", "can.voltage_signal": "PackVoltage", "can.current_signal": "PackCurrent"}
    p.update(extra)
    return [Parameter(k, value=v) for k, v in p.items()]


def _frames():
    """(frames to send, the voltages of the good BMS_Pack cycles, their cycle numbers, expected counts)."""
    db = cantools.database.load_file(str(DBC))
    pack, temps = db.get_message_by_name("BMS_Pack"), db.get_message_by_name("BMS_Temps")
    frames, volts, slots = [], [], []
    counts = dict.fromkeys(FRAME_KINDS, 0)
    for k in range(N_SLOTS):
        u = 48.0 if k < STEP_AT else 44.0
        data = pack.encode({"PackVoltage": u, "PackCurrent": 20.0, "PackSoc": 80})
        if k in MALFORMED:
            frames.append(can.Message(arbitration_id=pack.frame_id, data=data[:3], is_extended_id=False))
            counts["malformed"] += 1
        else:
            frames.append(can.Message(arbitration_id=pack.frame_id, data=data, is_extended_id=False))
            volts.append(u)
            slots.append(k)
            counts["decoded"] += 1
        if k % 10 == 5:  # an id the DBC does not know
            frames.append(can.Message(arbitration_id=0x7F0 + k % 7, data=b"\x01\x02", is_extended_id=False))
            counts["unknown"] += 1
        if k % 100 == 50:  # BMS_Pack's id as an extended frame: not the message either
            frames.append(can.Message(arbitration_id=pack.frame_id, data=data, is_extended_id=True))
            counts["unknown"] += 1
        if k % 50 == 20:  # another message of the DBC
            frames.append(can.Message(arbitration_id=temps.frame_id, data=temps.encode(
                {"CellTempMax": 35, "CellTempMin": 30}), is_extended_id=False))
            counts["other"] += 1
        if k in (70, 250):
            frames.append(can.Message(is_error_frame=True, arbitration_id=0, data=b""))
            counts["error_frames"] += 1
        if k == 120:
            frames.append(can.Message(arbitration_id=pack.frame_id, is_remote_frame=True, dlc=8))
            counts["remote_frames"] += 1
    return frames, volts, slots, counts


def _send_at_100hz(channel, frames):
    """The car: the frames on the virtual bus, BMS_Pack every 10 ms (the others in between)."""
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        t_next = time.monotonic()
        for f in frames:
            if f.arbitration_id == 0x100 and not f.is_extended_id and not f.is_remote_frame:
                t_next += 0.01
                time.sleep(max(0.0, t_next - time.monotonic()))
            bus.send(f)
    finally:
        bus.shutdown()


def test_can_frames_into_a_live_filter_node(ros_graph):
    channel = f"racecar_can_{os.getpid()}"
    filt = ros_graph.add(FilterNode(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter("report_on_start", value=False), Parameter("auto_rerun", value=False)]))
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS, parameter_overrides=_can_params(
        channel)))
    probe = ros_graph.node("can_probe", namespace=NS)
    battery = collect(probe, BatteryState, "battery")
    estimates = collect(probe, VoltageEstimate, "voltage_estimate")
    status = collect_status(probe)
    life = Lifecycle(ros_graph, probe)
    assert life.state() == "unconfigured"
    assert life.set("configure") and life.state() == "inactive"
    assert life.set("activate") and life.state() == "active"
    # the filter node and the probe matched to the bridge's publisher before the car starts sending
    assert ros_graph.spin_until(lambda: bridge.pub_battery.get_subscription_count() >= 2, timeout=180)

    frames, volts, slots, expect = _frames()
    sender = threading.Thread(target=_send_at_100hz, args=(channel, frames))
    sender.start()
    try:
        # events: every good frame published, and the status shows every frame sent
        assert ros_graph.spin_until(lambda: len(battery) >= len(volts), timeout=180), len(battery)
        assert ros_graph.spin_until(lambda: status and int(status_values(status[-1]).get("frames", -1)) == len(frames),
                                    timeout=120), status_values(status[-1]) if status else None
    finally:
        sender.join()
    s = status_values(status[-1])
    got = {k: int(s[k]) for k in FRAME_KINDS}
    print("frames sent:", len(frames), "status counters:", got, "expected:", expect)
    assert got == expect and sum(got.values()) == int(s["frames"]) == len(frames)
    assert int(s["published"]) == len(volts) and int(s["dropped"]) == 0 and s["state"] == "active"
    assert "unknown" in s["_message"] and s["_level"] == 1  # malformed frames make it a WARN

    # the good frames in order, voltage and current as sent, stamped on the 100 Hz cycle (malformed
    # cycles keep their slot), never at the time of receipt
    assert len(battery) == len(volts)
    np.testing.assert_allclose([m.voltage for m in battery], volts, atol=0.006)
    np.testing.assert_allclose([m.current for m in battery], -20.0, atol=0.06)
    ns = np.array([stamp_ns(m) for m in battery])
    np.testing.assert_array_equal(ns - ns[0], (np.array(slots) - slots[0]) * 10_000_000)
    assert abs(ns[0] * 1e-9 - time.time()) < 120  # the bus clock of the first frame: today
    assert all(m.location == f"virtual:{channel}" for m in battery)

    # the live filter node: every published sample accepted, the estimate follows the step
    last = ns[-1]  # the last sample completes the estimate stamped at it (the 10 ms grid of the stamps)
    assert ros_graph.spin_until(lambda: estimates and stamp_ns(estimates[-1]) >= last, timeout=120)
    assert estimates[-1].samples_accepted == len(volts)
    t_step = ns[slots.index(STEP_AT)]
    before = [e for e in estimates if t_step - 200_000_000 < stamp_ns(e) < t_step]
    after = [e for e in estimates if stamp_ns(e) > t_step + 500_000_000]
    print(f"estimate before the step {before[-1].voltage:.3f} V, at the end {estimates[-1].voltage:.3f} V")
    assert before and after
    assert abs(before[-1].voltage - 48.0) < 0.05 and abs(estimates[-1].voltage - 44.0) < 0.05
    assert all(abs(e.voltage - 44.0) < 0.2 for e in after)

    assert life.set("deactivate") and life.set("cleanup") and life.state() == "unconfigured"


def test_can_configure_refuses_what_does_not_fit_the_dbc():
    """The reasons configure gives (the lifecycle test checks they reach the node's status)."""
    chan = f"racecar_can_cfg_{os.getpid()}"

    def opened(**kw):
        base = dict(interface="virtual", channel=chan, dbc_file=str(DBC), message="BMS_Pack",
                    voltage_signal="PackVoltage")
        base.update(kw)
        src = CanSource(CanConfig(**base))
        try:
            src.open()
        finally:
            src.close()
        return src

    assert opened().rate_hz == 100.0  # from GenMsgCycleTime = 10 ms
    assert opened(message="0x100").msg.name == "BMS_Pack"
    assert opened(message="BMS_Temps", voltage_signal="CellTempMax").rate_hz == 1.0
    for kw, text in ((dict(message="BMS_Volts"), "can.message = 'BMS_Volts': not a message of the DBC; its "
                      "messages: BMS_Pack (0x100), BMS_Temps (0x101)"),
                     (dict(voltage_signal="U"), "can.voltage_signal = 'U': message BMS_Pack has no such signal"),
                     (dict(current_signal="I"), "can.current_signal = 'I'"),
                     (dict(dbc_file="/nonexistent/bms.dbc"), "can.dbc_file = '/nonexistent/bms.dbc': no such file"),
                     (dict(interface="nonesuch"), "can.interface = 'nonesuch': allowed"),
                     (dict(rate_hz=-1.0), "can.rate_hz = -1.0"),
                     (dict(interface="socketcan", channel="nonesuch0"), "can: cannot open bus can.interface = "
                      "'socketcan', can.channel = 'nonesuch0'")):
        with pytest.raises(SourceError) as ei:
            opened(**kw)
        assert text in str(ei.value), str(ei.value)
        assert "\n" not in str(ei.value)
    with pytest.raises(SourceError, match="not a readable DBC file"):
        opened(dbc_file=str(REPO_ROOT / "package.xml"))


def test_fault_codes_never_reach_a_live_filter_node(ros_graph, tmp_path):
    """An EV pack range (filter_node voltage_max_v 600): the DBC's "Fault" / "Unknown" codes (511.5 V /
    511 V as numbers) and values beyond the declared 500 V are counted by the bridge under their own
    names, never published; the filter node accepts exactly the good samples, its estimate is theirs."""
    from can_corpus import bank_data, bms_database, pack_data, write_bms_dbc

    dbc = write_bms_dbc(tmp_path / "ev.dbc")
    db = bms_database()
    channel = f"racecar_can_fault_{os.getpid()}"
    filt = ros_graph.add(FilterNode(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter("report_on_start", value=False), Parameter("auto_rerun", value=False),
        Parameter("voltage_max_v", value=600.0)]))
    bridge = ros_graph.add(LoggerBridge(context=ros_graph.context, namespace=NS, parameter_overrides=[
        Parameter(k, value=v) for k, v in {"source": "can", "can.interface": "virtual", "can.channel": channel,
                                            "can.dbc_file": str(dbc), "can.message": "BMS_Pack",
                                            "can.voltage_signal": "PackVoltage"}.items()]))
    probe = ros_graph.node("can_fault_probe", namespace=NS)
    battery = collect(probe, BatteryState, "battery")
    estimates = collect(probe, VoltageEstimate, "voltage_estimate")
    status = collect_status(probe)
    life = Lifecycle(ros_graph, probe)
    assert life.set("configure") and life.set("activate")
    assert ros_graph.spin_until(lambda: bridge.pub_battery.get_subscription_count() >= 2, timeout=180)
    raws = [890] * 100
    for k in (20, 40, 60):
        raws[k] = 1023  # Fault
    raws[50] = 1022  # Unknown
    raws[70] = 1010  # 505 V > the declared 500 V
    frames = [can.Message(arbitration_id=0x100, data=pack_data(db, r), is_extended_id=False) for r in raws]
    frames += [can.Message(arbitration_id=0x200, data=bank_data(db, k % 3, 40.0), is_extended_id=False)
               for k in range(6)]  # another message of the DBC, multiplexed
    sender = threading.Thread(target=_send_at_100hz, args=(channel, frames))
    sender.start()
    try:
        assert ros_graph.spin_until(lambda: status and int(status_values(status[-1]).get("frames", -1)) == len(frames),
                                    timeout=180), status_values(status[-1]) if status else None
    finally:
        sender.join()
    good = [r * 0.5 for r in raws if r == 890]
    assert ros_graph.spin_until(lambda: len(battery) >= len(good), timeout=120)
    assert ros_graph.spin_until(lambda: estimates and estimates[-1].samples_accepted == len(good), timeout=120), \
        estimates[-1].samples_accepted if estimates else None
    s = status_values(status[-1])
    print("status:", s["_message"])
    assert [m.voltage for m in battery] == good
    assert int(s["value_table"]) == 4 and int(s["value_table:PackVoltage=Fault"]) == 3
    assert int(s["value_table:PackVoltage=Unknown"]) == 1 and int(s["out_of_range:PackVoltage>max"]) == 1
    assert int(s["other"]) == 6 and s["_level"] == 1 and "4 value table, 1 out of range" in s["_message"]
    assert estimates[-1].samples_rejected_range == 0 and abs(estimates[-1].voltage - 445.0) < 0.01
    assert filt.get_parameter("voltage_max_v").value == 600.0
    assert life.set("deactivate") and life.set("cleanup")
