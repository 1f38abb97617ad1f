"""One measured voltage series means one thing everywhere (measured.series).

The same CSV goes to ``racecar_sim optimize --voltage-csv``, ``racecar_sim screen --voltage-csv``
and through filter_node's code path (the VoltageFilter, then the estimates -> series collector
that optimizer_node, sim_node and the main job's report use); the supply each one simulates with
is the same: same t, same u, same uncertainty. The last test runs the real filter_node and
optimizer_node on a ROS graph with the CSV as one logger batch.
"""
import numpy as np
import pytest

from racecar_sim_ros.analysis.optimize import request as optimize_request
from racecar_sim_ros.analysis import sensitivity
from racecar_sim_ros.cli.main import main
from racecar_sim_ros.measured import EstimateCollector, VoltageFilter, VoltageSeries
from racecar_sim_ros.model.sim import MeasuredVoltage

T0_S = 3.0  # the log's time of its first sample
RATE_HZ = 1000.0
LAUNCH_S = 1.0  # idle before the launch


def samples(bad: bool = False):
    """1 s idle at 48 V, then the sag of a launch and its recovery, 1 kS/s with noise; values are
    float32 numbers (what a logger batch carries). ``bad``: with a NaN, an out-of-range value and a
    repeated timestamp."""
    rng = np.random.default_rng(7)
    t = T0_S + np.arange(int(9.0 * RATE_HZ)) / RATE_HZ
    tr = t - T0_S - LAUNCH_S
    u = np.where(tr < 0, 48.0, 43.5 + 3.0 * (1 - np.exp(-np.clip(tr, 0, None) / 1.5)))
    u = (u + rng.normal(0, 0.03, t.size)).astype(np.float32).astype(np.float64)
    t = np.round(t, 6)
    if bad:
        u[500] = np.nan
        u[2500] = 250.0
        t[4000] = t[3999]
    return t, u


def write_csv(path, t, u):
    path.write_text("t_s,u_V\n" + "\n".join(f"{a!r},{b!r}" for a, b in zip(t.tolist(), u.tolist())) + "\n")
    return path


def filtered(t, u) -> VoltageFilter:
    """filter_node's VoltageFilter (its default settings) after the samples as one message."""
    flt = VoltageFilter()
    flt.add(np.round(t * 1e9).astype(np.int64), u)
    return flt


def node_path(t, u) -> MeasuredVoltage:
    """What the nodes simulate with: filter_node's filter over the samples, every estimate into the
    collector optimizer_node / sim_node / the main job use (as the VoltageEstimate messages carry
    them: stamp ns, voltage, uncertainty)."""
    flt = filtered(t, u)
    collector = EstimateCollector()
    for e in flt.estimates:
        collector.add("samples:ai0", e.t_ns, e.voltage, e.uncertainty)
    assert collector.samples and len(collector.samples) == len(flt.estimates)
    sup = collector.series().supply
    own = flt.supply()  # filter_node's own series (its filtering process)
    assert_same(sup, own)
    return sup


def assert_same(a: MeasuredVoltage, b: MeasuredVoltage) -> None:
    assert a.t.shape == b.t.shape
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-12, atol=0)
    assert a.uncertainty == pytest.approx(b.uncertainty, rel=1e-12)


@pytest.fixture
def spies(monkeypatch):
    """The supply ``optimize`` and ``screen`` hand to the analysis (and so to the simulation)."""
    got = {}
    real_opt, real_model = optimize_request.optimize_gear_ratio, sensitivity.CarModel

    def optimize_spy(*a, **kw):
        got["optimize"] = kw["supply"]
        return real_opt(*a, **kw)

    def model_spy(*a, **kw):
        got["screen"] = kw["supply"]
        return real_model(*a, **kw)

    monkeypatch.setattr(optimize_request, "optimize_gear_ratio", optimize_spy)  # what solve() dispatches to
    monkeypatch.setattr(sensitivity, "CarModel", model_spy)  # what the screen command imports when it runs
    return got


def test_optimize_screen_and_the_nodes_simulate_with_the_same_supply(tmp_path, spies, capsys):
    t, u = samples()
    csv = write_csv(tmp_path / "u.csv", t, u)
    assert main(["optimize", "--voltage-csv", str(csv), "--grid", "5", "--no-progress"]) == 0
    assert main(["screen", "--voltage-csv", str(csv), "--inputs", "U,m0", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "t = 0 at the launch" in out
    nodes = node_path(t, u)
    for name in ("optimize", "screen"):
        assert_same(spies[name], nodes)
    # what that series is: low-passed estimates every 10 ms from the launch on, the estimate's uncertainty
    s = spies["screen"]
    assert s.t[0] == 0 and np.allclose(np.diff(s.t), 0.01, atol=1e-9)
    assert s.t[-1] == pytest.approx(9.0 - LAUNCH_S, abs=0.02) and s.u[0] > 47.5 > s.u[5]
    assert 0.09 < s.uncertainty < 0.12  # calibration (0.2 % of ~46 V, 10 mV) + filtered noise
    assert VoltageSeries.from_csv(csv).t_offset_s == pytest.approx(T0_S + LAUNCH_S, abs=0.02)


def test_bad_samples_are_the_same_counted_rejections(tmp_path, spies, capsys):
    t, u = samples(bad=True)
    csv = write_csv(tmp_path / "u.csv", t, u)
    # a file is refused unless its repair is asked for; the repair drops what filter_node drops
    assert main(["optimize", "--voltage-csv", str(csv), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "NaN" in err and "out of range" in err and "repeated timestamp" in err and "repair" in err
    assert main(["screen", "--voltage-csv", str(csv), "--voltage-repair", "--inputs", "U,m0", "--no-progress"]) == 0
    assert "1 NaN/Inf dropped; 1 out of range dropped; 1 duplicate time dropped" in capsys.readouterr().out
    assert_same(spies["screen"], node_path(t, u))
    flt = filtered(t, u)
    rep = VoltageSeries.from_csv(csv, repair=True).report
    c = flt.counters
    assert (rep.nan_dropped, rep.out_of_range_dropped, rep.duplicate_dropped, rep.out_of_order_dropped) == \
        (c.rejected_nan, c.rejected_range, c.rejected_duplicate, c.rejected_order) == (1, 1, 1, 0)


def test_the_real_nodes_use_the_same_supply(tmp_path, ros_graph):
    """filter_node gets the CSV as one VoltageSamples batch; optimizer_node's series is the CLI's."""
    from conftest import require_rclpy

    require_rclpy()
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from racecar_sim_interfaces.msg import VoltageSamples
    from racecar_sim_ros.logs.stamps import ns_to_stamp
    from racecar_sim_ros.nodes.filter_node import FilterNode
    from racecar_sim_ros.nodes.optimizer_node import OptimizerNode

    t, u = samples()
    cli = VoltageSeries.from_csv(write_csv(tmp_path / "u.csv", t, u)).supply
    ros_graph.add(FilterNode(context=ros_graph.context, parameter_overrides=[
        Parameter("auto_rerun", value=False), Parameter("report_on_start", value=False)]))
    opt = ros_graph.add(OptimizerNode(context=ros_graph.context))
    pub = ros_graph.node("logger_bridge").create_publisher(
        VoltageSamples, "/racecar/battery_samples", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    # matched both ways (filter_node reads the samples, optimizer_node its estimates): events, not 0.5 s
    est_in = [s for s in opt.subscriptions if s.topic_name == "/racecar/voltage_estimate"]
    matched = lambda: pub.get_subscription_count() >= 1 and est_in[0].get_publisher_count() >= 1  # noqa: E731
    assert est_in and ros_graph.spin_until(matched, timeout=60)
    m = VoltageSamples()
    ns_to_stamp(int(round(t[0] * 1e9)), m.header.stamp)
    m.sequence, m.channel, m.sample_period, m.unit = 1, "ai0", 1.0 / RATE_HZ, "V"
    m.samples = u.astype(np.float32).tolist()
    pub.publish(m)
    n = len(filtered(t, u).estimates)
    assert ros_graph.spin_until(lambda: len(opt.voltage.samples) == n, timeout=60)
    assert_same(opt.voltage.supply(), cli)
