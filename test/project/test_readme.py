"""Every command in the README and in docs/*.md runs (or is named here with the test that runs it),
the printed gear-ratio answer in docs/ros.md is what the optimizer node answers today, the pages'
links resolve, and no file of the project cites a document outside the repository."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import installed_executable, require_rclpy
from racecar_sim_ros.nodes.infra.processes import stop_process

REPO = Path(__file__).resolve().parents[2]
README = (REPO / "README.md").read_text()
#: the user's documentation: the README first, then every page of docs/
PAGES = {"README.md": README, **{f"docs/{p.name}": p.read_text() for p in sorted((REPO / "docs").glob("*.md"))}}
pytestmark = pytest.mark.timeout(900)

# lines of the README and docs/ that need a running graph or a second terminal: where they are exercised
COVERED_ELSEWHERE = {
    "bash scripts/main_job.sh": "test_main_job.py (run_main_job on the sample log), CI",
    "bash scripts/test.sh": "CI (.ci/run)",
    "source scripts/env.sh": "scripts/test.sh sources it before pytest",
    "ros2 run racecar_sim_ros sim_node": "test_node_processes.py (the installed lib/ executable)",
    "suite": "test_node_processes.py::test_suite_starts_all_three_nodes",
    "ros2 launch racecar_sim_ros racecar_sim.launch.py": "test_install_layout.py (installed launch file); "
                                                         "test_ros_user.py (its nodes and params-file check)",
    "recorder out/session.mcap": "test_end_to_end.py (recorder, SIGTERM and SIGKILL)",
    "replay out/main_job/run.mcap": "test_end_to_end.py (replay of a voltage log); below: --help",
    "racecar_sim service-call": "test_readme_service_call below",
    "eval \"$(racecar_sim pit-env": "test_two_hosts.py (both sides' environments from exactly this line)",
    "foxglove_bridge": "test_foxglove_bridge.py (the installed executable, a real WebSocket client)",
    "logger_bridge": "test_readme_logger_bridge_lifecycle below (docs/logger_bridge.md's line, on python-can's virtual bus)",
    "ros2 lifecycle": "test_readme_logger_bridge_lifecycle below (the services ros2 lifecycle calls, by the "
                      "page's service-call line)",
}


def readme_commands(page=None):
    """The command lines of the ```sh blocks of one page, or of every page (README first)."""
    texts = [PAGES[page]] if page else PAGES.values()
    cmds = []
    for text in texts:
        for b in re.findall(r"```sh\n(.*?)```", text, re.S):
            for line in b.splitlines():
                line = line.split("  #")[0].strip()
                if line:
                    cmds.append(line)
    return cmds


@pytest.mark.parametrize("page", sorted(PAGES))
def test_every_readme_command_is_known(page):
    for c in readme_commands(page):
        assert c.startswith("racecar_sim ") or any(c.startswith(k) for k in COVERED_ELSEWHERE), \
            f"{page} command without a test: {c}"


def test_docs_pages_are_linked_and_every_link_resolves():
    assert len(README.splitlines()) <= 220  # the README: what a newcomer needs first, then where to read on
    for page in ("docs/model.md", "docs/model_study.md", "docs/ros.md", "docs/two_hosts.md", "docs/foxglove.md",
                 "docs/logger_bridge.md", "docs/development.md"):
        assert page in PAGES and f"]({page})" in README, f"the README does not point to {page}"
    for page, text in PAGES.items():
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", text):
            assert (REPO / page).parent.joinpath(target).exists(), f"{page}: link to {target}: no such file"


def test_no_file_cites_documents_outside_the_repository():
    cite = re.compile(r"shared[/]docs|\.\.[/]shared")
    roots = [REPO / d for d in ("racecar_sim_ros", "test", "scripts", "bench", "docs", "config")]
    files = [REPO / "README.md", *(p for r in roots for p in r.rglob("*") if p.is_file() and p.suffix != ".pyc")]
    cited = [f"{p.relative_to(REPO)}:{n}" for p in files for n, line in enumerate(
        p.read_text(errors="replace").splitlines(), 1) if cite.search(line)]
    assert len(files) > 100 and not cited, cited


def _run(cmd, cwd, env, timeout=600):
    p = subprocess.run(cmd, shell=True, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"{cmd}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    return p.stdout


def test_readme_offline_commands_run(tmp_path, ros_env):
    require_rclpy()
    (tmp_path / "data").symlink_to(REPO / "data")
    env = dict(ros_env)
    env["PATH"] = f"{installed_executable('racecar_sim').parent}{os.pathsep}{env.get('PATH', '')}"
    run = [c for c in readme_commands() if c.startswith("racecar_sim ") and not c.startswith("racecar_sim service-call")]
    assert len(run) >= 10
    for cmd in run:
        out = _run(cmd, tmp_path, env)
        print(f"$ {cmd}\n{out[-400:]}")
    for f in ("out/my_log.mcap", "out/compare/compare.png", "out/my_job/report.md", "out/run100/run.png",
              "out/run100/run.csv", "out/screen/fig7_a1.png", "out/my_car_calibrated.yaml"):
        assert (tmp_path / f).is_file(), f
    # the Python example
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    t, v, i = (float(x) for x in p.stdout.split())
    assert 9 < t < 11 and 50 < v < 60 and 200 < i < 300
    assert "usage: replay" in _run(f"{installed_executable('replay')} --help", tmp_path, env)


@pytest.mark.parametrize("page", ["docs/ros.md", "docs/laps.md"])  # a straight-line task, a lap task
def test_readme_service_call_prints_what_the_node_answers(tmp_path, node_process, ros_env, page):
    require_rclpy()
    cmd = next(c for c in readme_commands(page) if c.startswith("racecar_sim service-call"))
    shown = re.search(r"optimum_ratio=([0-9.]+).*objective_at_optimum=([0-9.]+)", PAGES[page])
    opt = node_process("optimizer_node")
    assert opt.wait_for_output("optimizer_node 0.1.0", timeout=60), opt.output()
    env = dict(ros_env)
    env["PATH"] = f"{installed_executable('racecar_sim').parent}{os.pathsep}{env.get('PATH', '')}"
    out = _run(cmd, tmp_path, env, timeout=120)
    got = re.search(r"optimum_ratio=([0-9.]+).*objective_at_optimum=([0-9.]+)", out)
    assert "success=True" in out
    assert float(got.group(1)) == pytest.approx(float(shown.group(1)), abs=1e-6)
    assert float(got.group(2)) == pytest.approx(float(shown.group(2)), abs=1e-6)
    assert opt.stop(signal.SIGINT) == 0


def test_readme_logger_bridge_lifecycle(tmp_path, ros_graph, ros_env):
    """docs/logger_bridge.md's logger_bridge line as written (its DBC from test/data, python-can's virtual bus
    instead of the car's can0: two -p appended) is /racecar/logger_bridge, the node `ros2 lifecycle
    set /racecar/logger_bridge ...` names; the page's service-call line configures it, the same
    line with `activate` activates it (what the ros2 lifecycle lines do)."""
    from lifecycle_msgs.srv import GetState

    require_rclpy()
    line = next(c for c in readme_commands("docs/logger_bridge.md") if c.startswith("logger_bridge "))
    lifecycle = [c for c in readme_commands("docs/logger_bridge.md") if c.startswith("ros2 lifecycle set ")]
    assert [c.split()[3] for c in lifecycle] == ["/racecar/logger_bridge"] * 2, lifecycle
    call = " ".join(next(x for x in PAGES["docs/logger_bridge.md"].split("`")  # inline code: a line break reads as a space
                         if x.startswith("racecar_sim service-call /racecar/logger_bridge/")).split())
    env = dict(ros_env)
    env["PATH"] = f"{installed_executable('racecar_sim').parent}{os.pathsep}{env.get('PATH', '')}"
    assert ros_graph.wait_for_nodes_gone(["/racecar/logger_bridge"])  # an earlier test's bridge has left the graph
    log = open(tmp_path / "bridge.log", "wb")
    bridge = subprocess.Popen(f"exec {line} -p can.interface:=virtual -p can.channel:=readme_{os.getpid()}", shell=True,
                              cwd=REPO / "test" / "data", env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        probe = ros_graph.node("readme_probe")
        client = probe.create_client(GetState, "/racecar/logger_bridge/get_state")
        assert ros_graph.call(client, GetState.Request(), timeout=120).current_state.label == "unconfigured"
        for label, state in (("configure", "inactive"), ("activate", "active")):
            out = _run(call.replace("{label: configure}", f"{{label: {label}}}"), tmp_path, env, timeout=120)
            assert "success=True" in out, out
            assert ros_graph.call(client, GetState.Request()).current_state.label == state
        # active, it publishes where filter_node listens
        assert ros_graph.spin_until(lambda: probe.count_publishers("/racecar/battery") >= 1, timeout=60)
    finally:
        stopped = stop_process(bridge, 60.0, signal.SIGINT)  # SIGKILL after that: nothing left behind
        log.close()
    assert bridge.returncode == 0 and not stopped.killed, (tmp_path / "bridge.log").read_text()
