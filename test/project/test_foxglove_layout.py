"""The shipped Foxglove pit layout (config/foxglove/pit_layout.json): valid JSON in the layout
format the Foxglove app exports and imports (configById + a layout tree of panel ids, user
scripts in userNodes), and every topic, field and service it names exists in a running suite.

Topics that the layout's own user scripts produce (``/studio_script/...``) exist only inside
Foxglove: for them the script's inputs must be suite topics and the fields a panel reads must be
fields of the script's output type.
"""
import json
import re

import pytest

from conftest import REPO_ROOT

LAYOUT = REPO_ROOT / "config" / "foxglove" / "pit_layout.json"
#: panel types of the layout (the app's panel type ids)
PANEL_TYPES = {"Tab", "Plot", "Gauge", "RawMessages", "CallService", "Table", "DiagnosticSummary",
               "DiagnosticStatusPanel", "3D"}
PATH_KEYS = {"value", "path", "topicPath", "topicToRender"}  # keys whose value is a message path
SCRIPT_PREFIX = "/studio_script/"


def _layout():
    return json.loads(LAYOUT.read_text())


def _panel_ids(node) -> list[str]:
    """The panel ids of a layout tree (a panel id or {first, second, direction})."""
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"first", "second", "direction"} and node["direction"] in ("row", "column"), node
    return _panel_ids(node["first"]) + _panel_ids(node["second"])


def _all_panels(layout) -> list[str]:
    ids, todo = [], _panel_ids(layout["layout"])
    while todo:
        pid = todo.pop(0)
        ids.append(pid)
        if pid.startswith("Tab!"):
            for tab in layout["configById"][pid]["tabs"]:
                todo += _panel_ids(tab["layout"])
    return ids


def _strings(config, keys):
    """Every string under one of ``keys`` anywhere in a panel config."""
    if isinstance(config, dict):
        for k, v in config.items():
            if k in keys and isinstance(v, str):
                yield v
            else:
                yield from _strings(v, keys)
    elif isinstance(config, list):
        for v in config:
            yield from _strings(v, keys)


def message_paths(layout) -> list[str]:
    return [p for c in layout["configById"].values() for p in _strings(c, PATH_KEYS)]


def split_path(path: str) -> tuple[str, list[str]]:
    """'/racecar/odom.pose.pose.position.x' -> ('/racecar/odom', ['pose', 'pose', 'position', 'x'])
    (indexing [..] and filters {..} dropped)."""
    plain = re.sub(r"\{[^}]*\}|\[[^\]]*\]", "", path)
    topic, *fields = plain.split(".")
    return topic, [f for f in fields if f]


def scene_topics(layout) -> set[str]:
    """The topics the 3D panels show (the keys of their ``topics`` settings)."""
    return {t for pid, c in layout["configById"].items() if pid.startswith("3D!") for t in c.get("topics", {})}


def scripts(layout) -> dict[str, dict]:
    """Output topic -> {inputs, source} of the layout's user scripts."""
    out = {}
    for node in layout["userNodes"].values():
        src = node["sourceCode"]
        output = re.search(r'export const output = "([^"]+)"', src)[1]
        inputs = json.loads(re.search(r"export const inputs = (\[[^\]]*\])", src)[1])
        out[output] = {"inputs": inputs, "source": src}
    return out


def test_layout_is_valid_json_in_the_apps_layout_format():
    layout = _layout()
    assert set(layout) >= {"configById", "layout", "userNodes", "globalVariables", "playbackConfig"}
    used = _all_panels(layout)
    assert sorted(used) == sorted(layout["configById"]), "every panel is placed once and has a config"
    assert len(used) == len(set(used))
    for pid in used:
        kind, _, name = pid.partition("!")
        assert kind in PANEL_TYPES and name, pid
    assert message_paths(layout) and all(p.startswith("/") for p in message_paths(layout))
    made = scripts(layout)
    assert made and all(t.startswith(SCRIPT_PREFIX) for t in made)
    for out, s in made.items():
        assert "export default function script(" in s["source"], out


def _field_type(type_name: str, fields: list[str]) -> str:
    """The ROS type at the end of ``fields`` inside ``type_name`` (AssertionError naming a field
    the type does not have)."""
    from racecar_sim_ros.nodes.infra.conversions import interface_class

    typ = type_name
    for f in fields:
        inner = re.sub(r"^sequence<([^,>]+).*>$", r"\1", typ)
        inner = re.sub(r"\[\d*\]$", "", inner)
        members = interface_class(inner).get_fields_and_field_types()
        assert f in members, f"{type_name}: no field {f!r} in {inner} (fields: {', '.join(members)})"
        typ = members[f]
    return typ


def test_the_lap_tab_shows_the_car_on_the_track_and_speed_and_energy_over_distance():
    layout = _layout()
    tab = next(t for t in layout["configById"]["Tab!pit"]["tabs"] if t["title"] == "Lap")
    panels = {pid: layout["configById"][pid] for pid in _panel_ids(tab["layout"])}
    assert {"/racecar/track", "/racecar/odom"} <= scene_topics({"configById": panels})  # the track and the car
    over_distance = {p["value"] for c in panels.values() if c.get("xAxisPath", {}).get("value") == "/racecar/state.s"
                     for p in c["paths"]}
    assert {"/racecar/state.v", "/racecar/state.e_cons"} <= over_distance
    xy = [c for c in panels.values() if c.get("xAxisPath", {}).get("value") == "/racecar/odom.pose.pose.position.x"]
    assert [p["value"] for c in xy for p in c["paths"]] == ["/racecar/odom.pose.pose.position.y"]


@pytest.fixture
def running_suite(node_process, ros_graph):
    node_process("suite", "--ros-args", "-p", "autostart:=false", "-p", "auto_rerun:=false")
    return ros_graph.node("layout_probe")


def test_every_topic_field_and_service_of_the_layout_exists_in_a_running_suite(running_suite, ros_graph):
    from racecar_sim_ros.nodes.infra.conversions import interface_class
    from racecar_sim_ros.nodes.infra.service_call import build_request

    layout = _layout()
    made = scripts(layout)
    wanted = {split_path(p)[0] for p in message_paths(layout)} - set(made)
    wanted |= {t for s in made.values() for t in s["inputs"]} | scene_topics(layout)
    services = {p for c in layout["configById"].values() for p in _strings(c, {"serviceName"})}
    assert wanted and services
    probe = running_suite
    graph_topics, graph_services = {}, {}

    def all_there():
        graph_topics.update({n: t[0] for n, t in probe.get_topic_names_and_types() if t})
        graph_services.update({n: t[0] for n, t in probe.get_service_names_and_types() if t})
        return wanted <= set(graph_topics) and services <= set(graph_services)
    assert ros_graph.spin_until(all_there, timeout=90, step=0.2), \
        f"not in the running suite: topics {sorted(wanted - set(graph_topics))}, services {sorted(services - set(graph_services))}"

    for path in message_paths(layout):
        topic, fields = split_path(path)
        if topic in made:  # a script's output: the fields are those of its Output type
            assert all(re.search(rf"\b{f}\s*:", made[topic]["source"]) for f in fields[:1]), path
            continue
        _field_type(graph_topics[topic], fields)  # every field on the way exists
    for cfg in layout["configById"].values():
        if "serviceName" in cfg:
            cls = interface_class(graph_services[cfg["serviceName"]], "srv")
            build_request(cls, cfg["requestPayload"])  # every field of the prefilled request exists, in range
    # the panels that plot numbers end in numeric fields
    numeric = {"double", "float", "int32", "uint32", "int64", "uint64", "int16", "uint16", "int8", "uint8"}
    for pid, cfg in layout["configById"].items():
        if pid.startswith(("Plot!", "Gauge!")):
            for path in _strings(cfg, {"value", "path"}):
                topic, fields = split_path(path)
                if topic not in made:
                    assert _field_type(graph_topics[topic], fields) in numeric, path
