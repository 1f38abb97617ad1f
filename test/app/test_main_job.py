"""The main job end to end (the README's first command, on the shipped sample log): the report
has every number, and the numbers are the ones in the recording."""
import json

import pytest

from conftest import require_rclpy

require_rclpy()

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from racecar_sim_ros.app.main_job import default_log, run_main_job  # noqa: E402

pytestmark = pytest.mark.timeout(600)


def test_main_job_report_matches_the_recording(tmp_path):
    out = tmp_path / "job"
    rep = run_main_job(out, default_log(), quiet=True)  # replay as fast as the nodes take it
    # the folder: report, data, one recording, the plots, node logs
    md = (out / "report.md").read_text()
    for f in rep["figures"].values():
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f
        assert f"]({f})" in md
    assert json.loads((out / "report.json").read_text())["mcap_counts"] == rep["mcap_counts"]
    # read the MCAP independently
    msgs = {}
    with open(out / "run.mcap", "rb") as fh:
        for _, ch, _, ros in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            msgs.setdefault(ch.topic, []).append(ros)
    assert {t: len(v) for t, v in msgs.items()} == rep["mcap_counts"]
    # the replayed log reached the graph: battery samples, with the synthetic dropouts and spikes counted
    mv = rep["measured_voltage"]
    assert mv["counters"]["rejected_nan"] > 0 and mv["counters"]["rejected_range"] > 0
    assert 30.0 < mv["mean_v"] < 50.0
    # every logged sample was replayed, recorded and accounted for by filter_node (accepted or rejected)
    with open(default_log(), "rb") as fh:
        n_log = sum(1 for _, ch, _ in make_reader(fh).iter_messages() if ch.topic == "/racecar/battery")
    assert len(msgs["/racecar/battery"]) == n_log
    status = {kv.key: kv.value for kv in msgs["/racecar/filter/status"][-1].status[0].values}
    counted = sum(int(status[f"battery.{k}"]) for k in ("accepted", "rejected_nan", "rejected_range",
                                                          "rejected_order", "rejected_duplicate"))
    assert counted == n_log, status
    # the filtering process with the measured voltage is the recorded report
    measured = [r for r in msgs["/racecar/sensitivity_report"] if r.voltage_source == "measured"][-1]
    f = rep["filtering"]
    assert f["kept"] == list(measured.kept) and "U" in f["kept"]
    a1 = dict(zip(measured.inputs, measured.a1_pct))
    # compared with the published table on the event time (docs/table_a1.md), the node's output beside it
    assert (f["comparison_output"], f["other_output"]) == ("event_time", measured.output_name) \
        == ("event_time", "speed_at_t_star")
    for row in f["table"]:
        assert row["a1_other_pct"] == pytest.approx(a1[row["input"]], rel=1e-9, abs=1e-12)
        assert row["a1_published_pct"] > 0 and row["a1_ours_pct"] >= 0
    assert len(f["table"]) == 29 and -1 <= f["spearman_vs_published"] <= 1
    assert measured.voltage_uncertainty < 1.0  # the measurement's, not Table 1's 2.4 V
    # every optimiser answer is in the report, and the last progress of each search is its optimum
    opt = rep["optimizer"]
    assert len(opt) == 8 and all(q["success"] for q in opt.values()), opt
    last = {}
    for p in msgs["/racecar/optimizer/progress"]:
        last[p.request_id] = p
    exact = [opt[k] for k in ("40kmh_exact_measured", "40kmh_exact_table1")]
    assert last[1].best_x == pytest.approx(exact[0]["optimum_ratio"], abs=1e-9)
    assert last[2].best_x == pytest.approx(exact[1]["optimum_ratio"], abs=1e-9)
    for key in ("40kmh_sprocket_measured", "100m_sprocket_measured"):
        q = opt[key]
        assert q["optimum_ratio"] == pytest.approx(q["z2"] / q["z1"]) and 3.0 <= q["optimum_ratio"] <= 5.0
    assert rep["optimizer_offline_check"]["40kmh"] == pytest.approx(opt["40kmh_exact_measured"]["optimum_ratio"],
                                                                     abs=1e-6)
    # sim_node ran on the measured voltage
    result = json.loads(msgs["/racecar/run_result"][-1].data)
    assert result["supply"] == "measured" and result["reached"]
    assert len(msgs["/racecar/state"]) == result["samples"]
    assert f"{result['event_time_s']:.4f} s" in rep["sim"]
    for text in ("0 -> 40 km/h", "100 m", "A1 event_time", "A1 speed_at_t_star", "Kept inputs", "Spearman"):
        assert text in md
    # every handoff confirmed by counts (issue 22): received = sent per stream, the recorder's share too,
    # and the recording compared with every counting publisher's final count
    assert len(rep["handoffs"]) == 6 and all(h["received"] == h["sent"] > 0 for h in rep["handoffs"].values()), \
        rep["handoffs"]
    assert rep["handoffs"]["replay -> filter_node /racecar/battery"]["sent"] == n_log
    assert rep["recording"]["complete"] is True, rep["recording"]
    assert "Handoffs (received/sent): replay -> filter_node /racecar/battery" in md
