"""Two hosts on one machine (issue 17): the suite on the "car", a client on the "pit laptop", one
link that drops.

The test makes two network namespaces joined by a veth pair (198.18.0.1/24 car, 198.18.0.2/24 pit,
addresses only inside the namespaces; deleted at the end) and sets each side up with exactly what
the README tells a team to run: ``eval "$(racecar_sim pit-env --side car|pit --peer OTHER --domain N)"``.
The suite, a recorder and (where it exists) the Foxglove bridge run in the car namespace; the pit
side is an rclpy client running as a child process in the pit namespace (a script written to a
temporary file, answering JSON lines), because this test process lives in neither.

Checked:
* the pit's service answer and action result equal the same calls made on the car side; the pit
  receives the live velocity and voltage estimate across the link; a WebSocket client in the pit
  namespace gets live messages from the car's Foxglove bridge;
* the link goes down for 5 s during a streaming replay: nothing arrives at the pit meanwhile (the
  traffic really goes over the veth; Fast DDS does not use its shared-memory transport between the
  namespaces: participants with only that transport in the two of them never meet), the pit
  receives again within 10 s of the link coming back, by itself; the car's recording is complete
  (every replayed sample, no hole in the velocity or the estimates, messages recorded during the
  outage) and filter_node's counters are those of the log, unchanged by the pit's absence;
* the link goes down for 5 s during a gear-ratio action: the pit's client ends with the server's
  word (the result, or the search cancelled because its client was gone), never hangs;
* the main job's default graph stays private (LOCALHOST, its own domain id, a Fast DDS profile with
  UDP on 127.0.0.1 and shared memory only): its suite is not
  visible from the pit namespace, even with its domain id, while a participant of that domain in
  the car namespace with the pit-env settings is.

Needs root (network namespaces); skipped without it. CI runs as root. The ``racecar_sim pit-env``
command itself is tested in process (as test/cli/test_cli.py does) and needs nothing.
"""
import json
import os
import queue
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import NodeProcess, installed_executable
from racecar_sim_ros.cli.main import main as cli_main
from racecar_sim_ros.cli.pit_env import MAX_DOMAIN
from racecar_sim_ros.nodes.infra.processes import stop_process

CAR_IP, PIT_IP, PREFIX = "198.18.0.1", "198.18.0.2", 24
DOMAIN = 42  # inside the namespaces: nothing else is on their network
DROP_S = 5.0  # the injected fault: the link is down this long
RECOVERY_S = 10.0  # the bound: the pit receives again within this long after the link is back
NS = "/racecar"
SERVICE = f"{NS}/optimize_gear_ratio"  # the service and the action share the name
SRV_TYPE = "racecar_sim_interfaces/srv/OptimizeGearRatio"
ACTION_TYPE = "racecar_sim_interfaces/action/OptimizeGearRatio"
SERVERS = [["service", SERVICE, SRV_TYPE], ["action", SERVICE, ACTION_TYPE]]
VELOCITY, ESTIMATE, BATTERY = f"{NS}/velocity", f"{NS}/voltage_estimate", f"{NS}/battery"
LIVE = [VELOCITY, ESTIMATE]
SUITE_NODES = [f"{NS}/sim_node", f"{NS}/filter_node", f"{NS}/optimizer_node"]
EXACT = dict(task="time_to_speed", target=40 / 3.6, lower=3.0, upper=5.0, method="exact")
ANNEALING = dict(task="time_to_speed", target=40 / 3.6, lower=3.0, upper=5.0, method="annealing", seed=17)
VELOCITY_HZ = 50.0
# the suite on the car: runs started on request (sim_node/start), paced in real time; no start-up screen
SUITE_ARGS = ["--ros-args", "-p", "autostart:=false", "-p", "publish_clock:=false", "-p", "real_time_factor:=1.0",
              "-p", f"publish_rate_hz:={VELOCITY_HZ}", "-p", "event.kind:=duration", "-p", "event.duration_s:=40.0",
              "-p", "use_measured_voltage:=false", "-p", "report_on_start:=false", "-p", "auto_rerun:=false"]
# the replayed log: 200 Hz battery voltage for 20 s with 3 NaN and 2 out-of-range samples
LOG_HZ, LOG_N, LOG_NAN, LOG_RANGE = 200, 4000, (500, 1700, 2900), (1000, 2500)

pytestmark = pytest.mark.timeout(240)

AGENT = r'''
"""A ROS client on one side of test_two_hosts: one JSON command per stdin line, one '@@ {json}' answer."""
import asyncio, bisect, json, sys, threading, time, traceback
import rclpy
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor
from racecar_sim_ros.logs import topics as contract
from racecar_sim_ros.nodes.infra.conversions import interface_class
from racecar_sim_ros.nodes.infra.qos import qos_for

TERMINAL = {4: "SUCCEEDED", 5: "CANCELED", 6: "ABORTED"}


def fields(msg):
    return {f: getattr(msg, f) for f in msg.get_fields_and_field_types()}


def until(pred, timeout, step=0.02):
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(step)
    return True


def arrival(got):
    """A callback that keeps when the transport received each message (time.monotonic() scale; the
    RMW's received_timestamp is wall time), not when a busy executor got to it."""
    def on_message(msg, info):
        now_mono, now_wall = time.monotonic(), time.time_ns()
        got.append(now_mono - max(0, now_wall - info["received_timestamp"]) * 1e-9)
    return on_message


class Agent:
    def __init__(self, name):
        rclpy.init()
        self.node = rclpy.create_node(name)
        self.executor = MultiThreadedExecutor(num_threads=2)
        self.executor.add_node(self.node)
        threading.Thread(target=self.executor.spin, daemon=True).start()
        self.arrivals, self.clients, self.goal, self.feedback = {}, {}, None, []

    def cmd_nodes(self, c=None):
        return {"nodes": sorted(f"{ns.rstrip('/')}/{n}" for n, ns in self.node.get_node_names_and_namespaces())}

    def cmd_wait_nodes(self, c):
        ok = until(lambda: set(c["names"]) <= set(self.cmd_nodes()["nodes"]), c["timeout"], 0.1)
        return {"ok": ok, **self.cmd_nodes()}

    def client(self, kind, name, type_name):
        if (kind, name) not in self.clients:
            self.clients[kind, name] = (self.node.create_client(interface_class(type_name, "srv"), name)
                                        if kind == "service" else ActionClient(self.node, interface_class(type_name), name))
        return self.clients[kind, name]

    def ready(self, kind, name, type_name):
        cl = self.client(kind, name, type_name)
        return cl.service_is_ready() if kind == "service" else cl.server_is_ready()

    def cmd_forget(self, c):
        cl = self.clients.pop((c["kind"], c["name"]), None)
        if cl is not None:
            cl.destroy() if c["kind"] == "action" else self.node.destroy_client(cl)
        return {"ok": cl is not None}

    def cmd_wait_ready(self, c):
        return {"ok": until(lambda: all(self.ready(*s) for s in c["servers"]), c["timeout"], 0.1)}

    def cmd_call(self, c):
        cl = self.client("service", c["name"], c["type"])
        fut = cl.call_async(cl.srv_type.Request(**c["request"]))
        ok = until(fut.done, c["timeout"])
        return {"ok": ok, "response": fields(fut.result()) if ok else None}

    def cmd_subscribe(self, c):
        for name in c["topics"]:
            t = next(t for t in vars(contract).values() if isinstance(t, contract.Topic) and contract.full(t.name) == name)
            got = self.arrivals.setdefault(name, [])
            self.node.create_subscription(interface_class(t.type), name, arrival(got), qos_for(t))
        return {"ok": True}

    def counts(self):
        return {t: len(a) for t, a in self.arrivals.items()}

    def cmd_wait_counts(self, c):
        ok = until(lambda: all(len(self.arrivals[t]) >= n for t, n in c["counts"].items()), c["timeout"])
        return {"ok": ok, "counts": self.counts()}

    def first_after(self, topic, t):
        a = self.arrivals[topic]
        i = bisect.bisect_right(a, t)
        return a[i] if i < len(a) else None

    def cmd_wait_after(self, c):
        ok = until(lambda: all(self.first_after(t, c["after"]) is not None for t in c["topics"]), c["timeout"])
        return {"ok": ok, "first": {t: self.first_after(t, c["after"]) for t in c["topics"]}, "counts": self.counts()}

    def cmd_arrivals(self, c):
        return {"arrivals": {t: a[bisect.bisect_left(a, c["since"]):] for t, a in self.arrivals.items()}}

    def cmd_goal(self, c):
        cl = self.client("action", c["name"], c["type"])
        self.feedback = []
        fut = cl.send_goal_async(interface_class(c["type"]).Goal(**c["goal"]),
                                 feedback_callback=lambda fb: self.feedback.append(time.monotonic()))
        if not until(fut.done, c["timeout"]) or not fut.result().accepted:
            return {"ok": False, "accepted": fut.done() and fut.result().accepted}
        h = fut.result()
        self.goal = {"handle": h, "client": cl, "result": h.get_result_async(), "requests": 1, "asked": time.monotonic()}
        ok = until(lambda: len(self.feedback) >= c["feedback"] or self.goal["result"].done(), c["timeout"])
        return {"ok": ok, "feedback": len(self.feedback)}

    def cmd_result(self, c):
        """The goal's result; asked again when nothing came for requery_s (a lost request or answer)
        or the status says it is over, once the server is back; 'lost' after the timeout."""
        g = self.goal
        deadline = time.monotonic() + c["timeout"]
        while not g["result"].done() and time.monotonic() < deadline:
            now = time.monotonic()
            quiet = now - max([g["asked"]] + self.feedback[-1:])
            over = g["handle"].status in TERMINAL and now - g["asked"] > 1.0
            if (quiet > c["requery_s"] or over) and g["client"].server_is_ready():
                g["result"], g["asked"] = g["handle"].get_result_async(), now
                g["requests"] += 1
            time.sleep(0.05)
        out = {"requests": g["requests"], "feedback": self.feedback}
        if not g["result"].done():
            return {"status": "lost", **out}
        r = g["result"].result()
        return {"status": TERMINAL.get(r.status, str(r.status)), "result": fields(r.result), **out}

    def cmd_foxglove(self, c):
        import websockets

        async def run():
            ops, channel, frames = [], None, 0
            async with websockets.connect(c["url"], subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
                                          open_timeout=c["timeout"], max_size=None) as ws:
                deadline = time.monotonic() + c["timeout"]
                while frames < c["frames"] and time.monotonic() < deadline:
                    try:
                        m = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
                    except asyncio.TimeoutError:
                        break
                    if isinstance(m, bytes):
                        frames += m[:1] == b"\x01"
                        continue
                    op = json.loads(m)
                    ops.append(op.get("op"))
                    for ch in op.get("channels", []) if op.get("op") == "advertise" and channel is None else []:
                        if ch["topic"] == c["topic"]:
                            channel = ch
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": ch["id"]}]}))
                return {"ok": frames >= c["frames"], "ops": ops, "channel": channel, "frames": frames,
                        "subprotocol": ws.subprotocol}
        return asyncio.run(run())


def main():
    agent = Agent(sys.argv[1])
    print("@@ " + json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        c = json.loads(line)
        if c["cmd"] == "quit":
            break
        try:
            out = getattr(agent, "cmd_" + c["cmd"])(c)
        except Exception as e:
            out = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}
        print("@@ " + json.dumps(out), flush=True)
    agent.executor.shutdown(timeout_sec=1.0)
    agent.node.destroy_node()
    rclpy.try_shutdown()


main()
'''


# ------------------------------------------------------------------------------ pit-env, in process

def pit_env(capsys, *args):
    """(exit code, stdout, stderr) of ``racecar_sim pit-env ARGS`` run in this process."""
    code = cli_main(["pit-env", *args])
    out, err = capsys.readouterr()
    return code, out, err


def shell_env(text: str) -> dict:
    """The environment a POSIX shell has after ``eval`` of ``text`` (what `eval "$(...)"` does)."""
    r = subprocess.run(["bash", "-c", 'eval "$1" && env -0', "bash", text], capture_output=True, timeout=30, check=True,
                       env={**os.environ, "ROS_LOCALHOST_ONLY": "1"})
    return dict(kv.split("=", 1) for kv in r.stdout.decode().split("\0") if "=" in kv)


def test_pit_env_prints_the_settings_of_each_side(capsys):
    before = dict(os.environ)
    code, out, err = pit_env(capsys, "--side", "pit", "--peer", "192.168.1.20", "--domain", "42")
    assert code == 0 and not err
    env = shell_env(out)
    assert (env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"], env["ROS_STATIC_PEERS"]) == \
        ("42", "SUBNET", "192.168.1.20")
    assert "ROS_LOCALHOST_ONLY" not in env  # it would override the range
    profile = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"])  # nodes.infra.delivery's short participant lease
    assert env["FASTDDS_DEFAULT_PROFILES_FILE"] == str(profile) and "leaseDuration" in profile.read_text()
    assert dict(os.environ) == before  # printing changed nothing here
    # the car side names the pit laptop(s): two peers, one variable
    code, out, _ = pit_env(capsys, "--side", "car", "--peer", "192.168.1.30", "--peer", "192.168.1.31", "--domain", "7")
    env = shell_env(out)
    assert code == 0 and env["ROS_STATIC_PEERS"] == "192.168.1.30;192.168.1.31" and env["ROS_DOMAIN_ID"] == "7"
    assert out.startswith("# racecar_sim pit-env: the car side") and "\n# next: suite" in out


def test_pit_env_domain_defaults_to_the_shells_and_a_users_profile_is_kept(capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "17")
    _, out, _ = pit_env(capsys, "--side", "car", "--peer", "10.0.0.2")
    assert "export ROS_DOMAIN_ID=17\n" in out
    monkeypatch.delenv("ROS_DOMAIN_ID")
    _, out, _ = pit_env(capsys, "--side", "car", "--peer", "10.0.0.2")
    assert "export ROS_DOMAIN_ID=0\n" in out  # ROS's default
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/etc/team/fastdds.xml")
    _, out, _ = pit_env(capsys, "--side", "pit", "--peer", "10.0.0.1")
    assert "PROFILES_FILE=" not in out and "# keeping your Fast DDS profile /etc/team/fastdds.xml" in out


@pytest.mark.parametrize("args,message", [
    (["--peer", "car.local"], "--peer 'car.local': not an IPv4 address"),
    (["--peer", "192.168.1.300"], "--peer '192.168.1.300': not an IPv4 address"),
    (["--peer", "fe80::1"], "--peer 'fe80::1': an IPv6 address"),
    (["--peer", "127.0.0.1"], "--peer '127.0.0.1': not a host's address"),
    (["--peer", "239.255.0.1"], "--peer '239.255.0.1': not a host's address"),
    (["--peer", "0.0.0.0"], "--peer '0.0.0.0': not a host's address"),
    (["--peer", "10.0.0.2", "--domain", "102"], f"--domain '102': allowed 0..{MAX_DOMAIN} (Fast DDS on Linux"),
    (["--peer", "10.0.0.2", "--domain", "-1"], f"--domain '-1': allowed 0..{MAX_DOMAIN}"),
    (["--peer", "10.0.0.2", "--domain", "4x"], f"--domain '4x': not an integer (allowed 0..{MAX_DOMAIN})"),
])
def test_pit_env_refuses_a_bad_address_or_domain_in_one_line(capsys, args, message):
    code, out, err = pit_env(capsys, "--side", "pit", *args)
    assert code == 2 and not out
    assert err.count("\n") == 1 and err.startswith(f"racecar_sim pit-env: error: {message}"), err


def test_pit_env_refuses_a_bad_domain_inherited_from_the_shell(capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "150")
    code, _, err = pit_env(capsys, "--side", "pit", "--peer", "10.0.0.1")
    assert code == 2 and "ROS_DOMAIN_ID '150': allowed 0..101" in err and "ephemeral port range" in err
    with pytest.raises(SystemExit):  # argparse: the side is one of two
        cli_main(["pit-env", "--side", "paddock", "--peer", "10.0.0.1"])


# ------------------------------------------------------------------------------- the two hosts

def need_root():
    if os.geteuid() != 0:
        pytest.skip("needs root: the test makes two network namespaces and a veth pair (CI runs as root)")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2 (`ip`) for the network namespaces")


def ip(*args):
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, f"ip {' '.join(args)}: {r.stderr.strip()}"


class Agent:
    """The agent script running in one namespace; :meth:`ask` sends a command and returns the answer."""

    def __init__(self, ns: str, name: str, script: Path, env: dict, log: Path):
        self.name, self.log_path = name, log
        self._log = open(log, "wb")
        self.proc = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, str(script), name], env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log, text=True)
        self._answers: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self._expect("start", 120)

    def _read(self):
        for line in self.proc.stdout:
            if line.startswith("@@ "):
                self._answers.put(json.loads(line[3:]))
        self._answers.put(None)

    def _expect(self, what, timeout):
        try:
            out = self._answers.get(timeout=timeout)
        except queue.Empty:
            out = None
        if out is None or "error" in out:
            pytest.fail(f"{self.name}: no answer to {what} within {timeout:g} s: {out}\n{self.output()[-3000:]}")
        return out

    def ask(self, cmd: str, timeout: float = 60.0, **fields) -> dict:
        """Send ``cmd`` (its own bound: ``timeout`` [s]); the answer within that plus a margin."""
        self.proc.stdin.write(json.dumps({"cmd": cmd, "timeout": timeout, **fields}) + "\n")
        self.proc.stdin.flush()
        return self._expect(cmd, timeout + 30)

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def close(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write('{"cmd": "quit"}\n')
                self.proc.stdin.flush()
                self.proc.wait(10)
            except (OSError, subprocess.TimeoutExpired):
                pass
        stop_process(self.proc, 10.0)  # SIGINT, then SIGKILL, if it still runs
        self._log.close()


class TwoHosts:
    """Namespaces ``<tag>-car`` and ``<tag>-pit`` joined by a veth pair, the processes started in
    them, and their deletion (:meth:`close`)."""

    def __init__(self, tmp: Path, tag: str):
        self.tmp, self.ns = tmp, {"car": f"{tag}-car", "pit": f"{tag}-pit"}
        self.veth = {"car": f"{tag[:10]}c", "pit": f"{tag[:10]}p"}
        self.procs: list = []
        self.agent_script = tmp / "agent.py"
        self.agent_script.write_text(AGENT)
        self.made: list[str] = []
        try:
            for side in ("car", "pit"):
                ip("netns", "add", self.ns[side])
                self.made.append(self.ns[side])
            # made in the car namespace, one end moved to the pit's: nothing is added to the root namespace
            ip("-n", self.ns["car"], "link", "add", self.veth["car"], "type", "veth", "peer", "name", self.veth["pit"])
            ip("-n", self.ns["car"], "link", "set", self.veth["pit"], "netns", self.ns["pit"])
            for side, addr in (("car", CAR_IP), ("pit", PIT_IP)):
                ip("-n", self.ns[side], "addr", "add", f"{addr}/{PREFIX}", "dev", self.veth[side])
                ip("-n", self.ns[side], "link", "set", "lo", "up")
                ip("-n", self.ns[side], "link", "set", self.veth[side], "up")
        except BaseException:
            self.close()
            raise

    def link(self, up: bool) -> float:
        """The car's end of the link up or down (the pit's loses its carrier); returns time.monotonic()."""
        ip("-n", self.ns["car"], "link", "set", self.veth["car"], "up" if up else "down")
        return time.monotonic()

    def side_env(self, side: str, domain: int = DOMAIN) -> dict:
        """This test's environment after ``eval "$(racecar_sim pit-env --side SIDE --peer OTHER --domain N)"``."""
        cmd = (f"{shlex.quote(str(installed_executable('racecar_sim')))} pit-env --side {side} "
               f"--peer {PIT_IP if side == 'car' else CAR_IP} --domain {domain}")
        r = subprocess.run(["bash", "-c", f'eval "$({cmd})" && env -0'], capture_output=True, timeout=120,
                           env=dict(os.environ))
        assert r.returncode == 0, r.stderr.decode()
        return dict(kv.split("=", 1) for kv in r.stdout.decode().split("\0") if "=" in kv)

    def start(self, side: str, name: str, argv: list, env: dict) -> NodeProcess:
        """An executable in the side's namespace (output in <tmp>/<name>.log)."""
        p = NodeProcess(Path(shutil.which("ip")), ["netns", "exec", self.ns[side], *map(str, argv)], env,
                        self.tmp / f"{name}.log")
        self.procs.append(p)
        return p

    def agent(self, side: str, name: str, env: dict) -> Agent:
        a = Agent(self.ns[side], name, self.agent_script, env, self.tmp / f"{name}.log")
        self.procs.append(a)
        return a

    def close(self):
        for p in reversed(self.procs):
            p.close()
        for ns in self.made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)  # takes the veth with it


def write_log(path: Path) -> Path:
    """The replayed measured log: LOG_N BatteryState samples at LOG_HZ (from t = 1 s), NaN at
    LOG_NAN and -105.2 V (a spike to the ADC rail) at LOG_RANGE."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import BatteryState

    from racecar_sim_ros.logs.mcap_io import McapRecorder

    with McapRecorder(path) as rec:
        rec.add_topic(BATTERY, "sensor_msgs/msg/BatteryState")
        for k in range(LOG_N):
            ns = 10**9 + k * 10**9 // LOG_HZ
            m = BatteryState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 10**9)
            m.voltage = float("nan") if k in LOG_NAN else -105.2 if k in LOG_RANGE else 48.0 - 0.05 * k / LOG_HZ
            rec.write(BATTERY, serialize_message(m), log_time_ns=ns)
    return path


def foxglove_bridge_problem() -> str | None:
    """Why the Foxglove part cannot run here, or None."""
    try:
        import websockets  # noqa: F401

        import racecar_sim_ros.nodes.foxglove_bridge  # noqa: F401
    except ImportError as e:
        return f"racecar_sim_ros.nodes.foxglove_bridge or websockets not importable ({e})"
    return None


#: annealing evaluations of the car's searches (test config): ~25 s on this 2-core machine (6 s to abort), so a
#: goal is still running through the link drop (DROP_S) and the lease lapse (the tests check it)
LONG_SEARCH_EVALUATIONS = 12000


def long_search_config(tmp: Path) -> Path:
    """The shipped optimiser config with a search long enough to outlast the fault (the 0.3 kernel
    ends the default 2000-evaluation annealing in about 2 s: before the lease had lapsed)."""
    import yaml

    from racecar_sim_ros.analysis.optimize import default_config_path

    cfg = yaml.safe_load(default_config_path().read_text())
    cfg["annealing"].update(maxiter=LONG_SEARCH_EVALUATIONS // 2, max_evaluations=LONG_SEARCH_EVALUATIONS)
    cfg["limits"]["simulations"] = 2 * LONG_SEARCH_EVALUATIONS
    path = tmp / "optimization_long_search.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


class Car:
    """The running two-host set-up of the module."""

    def __init__(self, net: TwoHosts, tmp: Path):
        self.net, self.tmp = net, tmp
        self.env = {side: net.side_env(side) for side in ("car", "pit")}
        self.mcap = tmp / "car.mcap"
        from racecar_sim_ros.logs import topics

        self.recorder = net.start("car", "recorder", [installed_executable("recorder"), self.mcap, "--topics",
                                                      *topics.RECORDED], self.env["car"])
        self.suite = net.start("car", "suite", [installed_executable("suite"), *SUITE_ARGS, "-p",
                                                f"optimization_file:={long_search_config(tmp)}"], self.env["car"])
        self.bridge, self.bridge_problem = None, foxglove_bridge_problem()
        if self.bridge_problem is None:
            self.bridge = net.start("car", "foxglove_bridge", [sys.executable, "-m", "racecar_sim_ros.nodes.foxglove_bridge",
                                                               "--address", CAR_IP, "--port", "0"], self.env["car"])
        self.car = net.agent("car", "car_console", self.env["car"])
        self.pit = net.agent("pit", "pit_laptop", self.env["pit"])
        got = self.car.ask("wait_nodes", names=SUITE_NODES, timeout=180)
        assert got["ok"], f"car: {got['nodes']}\n{self.suite.output()[-3000:]}"
        got = self.pit.ask("wait_nodes", names=SUITE_NODES, timeout=60)
        assert got["ok"], f"the pit does not see the car's suite: {got['nodes']}"
        for a in (self.car, self.pit):
            assert a.ask("wait_ready", servers=SERVERS, timeout=60)["ok"], f"{a.name}: {SERVICE} not ready"

    def logs(self) -> str:
        return "\n".join(f"--- {p.log_path.name}\n{p.output()[-2000:]}" for p in self.net.procs)


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    need_root()
    tmp = tmp_path_factory.mktemp("two_hosts")
    net = TwoHosts(tmp, f"rc{os.getpid() % 100000}")
    try:
        yield Car(net, tmp)
    finally:
        net.close()


# ------------------------------------------------------------------------------------ the tests

def comparable(answer: dict) -> dict:
    """An optimiser answer without what differs between two runs of the same search: its wall time."""
    return {**{k: v for k, v in answer.items() if k != "wall_time"},
            "message": re.sub(r"\d+\.\d+ s\)", "s)", answer["message"])}


def ask_optimizer(agent: Agent, request: dict, requery_s: float = 30.0) -> tuple[dict, dict]:
    """(the service's answer, the action's result) for ``request`` from one side."""
    r = agent.ask("call", name=SERVICE, type=SRV_TYPE, request=request, timeout=120)
    assert r["ok"] and r["response"]["success"], (agent.name, r)
    g = agent.ask("goal", name=SERVICE, type=ACTION_TYPE, goal=request, feedback=1, timeout=120)
    assert g["ok"], (agent.name, g)
    res = agent.ask("result", timeout=180, requery_s=requery_s)
    assert res["status"] == "SUCCEEDED" and res["feedback"], (agent.name, res)
    return r["response"], res["result"]


def test_the_pit_gets_the_answers_the_car_gets(car):
    pit_service, pit_action = ask_optimizer(car.pit, EXACT)
    car_service, car_action = ask_optimizer(car.car, EXACT)
    assert comparable(pit_service) == comparable(car_service)
    assert comparable(pit_action) == comparable(car_action)
    assert comparable(pit_action) == comparable(pit_service)  # the goal answers what the service answers
    assert 3.0 < pit_service["optimum_ratio"] < 5.0


def test_the_pit_connects_to_the_cars_foxglove_bridge(car):
    if car.bridge is None:
        pytest.skip(f"no Foxglove bridge: {car.bridge_problem}")
    assert car.bridge.wait_for_output("serving ws://", 120), car.bridge.output()[-3000:]
    url = re.search(r"serving (ws://[^\s]+)", car.bridge.output())[1]
    assert url.startswith(f"ws://{CAR_IP}:"), url
    topic = f"{NS}/filter/status"  # 1 Hz from filter_node, whatever else runs
    got = car.pit.ask("foxglove", url=url, topic=topic, frames=2, timeout=60)
    assert got["ok"], (got, car.bridge.output()[-3000:])
    assert got["ops"][0] == "serverInfo" and got["channel"]["schemaName"] == "diagnostic_msgs/msg/DiagnosticArray"


def drop_link(net: TwoHosts) -> tuple[float, float, int, int]:
    """The fault: the link down for DROP_S; (monotonic down, monotonic up, wall down [ns], wall up [ns])."""
    wall_down = time.time_ns()
    t_down = net.link(False)
    try:
        time.sleep(DROP_S)  # the fault injected is a duration: the only wall-time wait of the test
    finally:
        t_up = net.link(True)
        wall_up = time.time_ns()
    return t_down, t_up, wall_down, wall_up


# two 12,000-evaluation searches in one test (the goal, then the car's own call): ~2 min each on a busy machine
@pytest.mark.timeout(600)
@pytest.mark.parametrize("other_client", [True, False], ids=["another-client-stays", "the-only-client"])
def test_a_link_drop_during_a_gear_ratio_action_ends_with_the_servers_word(car, other_client):
    """The pit's goal survives the outage while another client of the action (the car's console) is
    there: the pit gets the result, the same as the car's; without one the car cancels the search
    once the pit's participant lease has run out, and the pit gets that answer when the link is back."""
    if not other_client:
        car.car.ask("forget", kind="action", name=SERVICE)
    g = car.pit.ask("goal", name=SERVICE, type=ACTION_TYPE, goal=ANNEALING, feedback=5, timeout=120)
    assert g["ok"], g
    t_down, t_up, _, _ = drop_link(car.net)
    r = car.pit.ask("result", timeout=120, requery_s=2.0)
    print(f"action after the drop: {r['status']} ({r.get('result', {}).get('message')}); "
          f"{r['requests']} result requests, {time.monotonic() - t_up:.1f} s after the link was back")
    # the client recovered by itself: it saw the gap, asked again once the server was back, got the server's answer
    assert r["status"] != "lost", (r, car.logs())
    assert r["requests"] > 1
    assert not [t for t in r["feedback"] if t_down + 0.5 < t < t_up], "feedback arrived while the link was down"
    if other_client:
        assert r["status"] == "SUCCEEDED", r
        # the search outlasted the fault: it still sent feedback after the link was back
        assert [t for t in r["feedback"] if t > t_up], ("the search ended before the link was back: "
                                                        "raise LONG_SEARCH_EVALUATIONS", r["result"])
        car_r = car.car.ask("call", name=SERVICE, type=SRV_TYPE, request=ANNEALING, timeout=180)
        assert comparable(r["result"]) == comparable(car_r["response"])  # the same search as on the car
    else:
        assert r["status"] == "ABORTED" and not r["result"]["success"], r
        assert "its client is gone" in r["result"]["message"], r
    assert car.suite.proc.poll() is None and car.recorder.proc.poll() is None


def test_a_link_drop_during_a_streaming_replay(car):
    log = write_log(car.tmp / "measured.mcap")
    for a in (car.pit, car.car):
        assert a.ask("subscribe", topics=LIVE)["ok"]
    r = car.car.ask("call", name=f"{NS}/sim_node/start", type="std_srvs/srv/Trigger", request={}, timeout=60)
    assert r["ok"] and r["response"]["success"], r
    # confirmed from filter_node's side too: the replay's writer can match it before it matches the writer,
    # and what is sent meanwhile never reaches it (CI: the first 113 samples missing from its counts)
    replay = car.net.start("car", "replay", [installed_executable("replay"), log, "--rate", "1", "--no-clock",
                                             "--wait-for", BATTERY, "--min-subscribers", "2",
                                             "--confirmed-by", f"{BATTERY}=2"], car.env["car"])
    got = car.pit.ask("wait_counts", counts={VELOCITY: 20, ESTIMATE: 20}, timeout=120)
    assert got["ok"], (got, car.logs())
    t_down, t_up, wall_down, wall_up = drop_link(car.net)
    back = car.pit.ask("wait_after", topics=LIVE, after=t_up, timeout=60)
    assert back["ok"], (back, car.logs())
    latency = {t: back["first"][t] - t_up for t in LIVE}
    print(f"pit receives again {latency} s after the link is back")
    assert all(v < RECOVERY_S for v in latency.values()), latency
    for side, agent in (("pit", car.pit), ("car", car.car)):
        arrivals = agent.ask("arrivals", since=t_down)["arrivals"]
        during = {t: sum(t_down + 0.5 < x < t_up for x in arrivals[t]) for t in LIVE}
        if side == "pit":  # nothing crossed the link while it was down: the traffic goes over the veth
            assert during == {t: 0 for t in LIVE}, during
        else:  # the car's own client kept receiving meanwhile
            assert during[VELOCITY] > 0.5 * (DROP_S - 0.5) * VELOCITY_HZ and during[ESTIMATE] > 0, during
    assert replay.proc.wait(timeout=120) == 0, replay.output()[-3000:]  # every sample delivered to the car's readers
    waited = [ln for ln in replay.output().splitlines() if f"{BATTERY}: writer matched" in ln]
    print(*waited)  # who the replay waited for: every reader the graph shows, filter_node and the recorder among them
    assert waited and f"{NS}/filter_node" in waited[0].split("confirmed by")[1], replay.output()[-3000:]
    # stop the car: the suite (filter_node's final status), the bridge, then the recorder (finishes the file)
    assert car.suite.stop(signal.SIGINT, 60) == 0, car.suite.output()[-3000:]
    if car.bridge is not None:
        car.bridge.stop(signal.SIGINT, 60)
    assert car.recorder.stop(signal.SIGINT, 60) == 0, car.recorder.output()[-3000:]
    check_recording(car.mcap, wall_down, wall_up)


def _decoded(mcap: Path, topic: str, type_name: str) -> list:
    from rclpy.serialization import deserialize_message

    from racecar_sim_ros.logs.mcap_io import read_messages
    from racecar_sim_ros.nodes.infra.conversions import interface_class

    cls = interface_class(type_name)
    return [(m.log_time_ns, deserialize_message(m.data, cls)) for m in read_messages(mcap, [topic])]


def _stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def check_recording(mcap: Path, wall_down: int, wall_up: int) -> None:
    """The car's recording is complete and has no hole, through the outage; filter_node's counters
    are those of the log."""
    from racecar_sim_ros.logs.mcap_io import read_metadata

    meta = read_metadata(mcap)["racecar_sim_ros.recording"]
    assert meta["complete"] == "true" and meta["missed_total"] == "0", meta
    battery = _decoded(mcap, BATTERY, "sensor_msgs/msg/BatteryState")
    stamps = [round(_stamp_s(m) * LOG_HZ) for _, m in battery]
    assert stamps == [LOG_HZ + k for k in range(LOG_N)]  # every replayed sample, in order
    outage = sum(wall_down < t < wall_up for t, _ in battery)
    assert outage > 0.5 * DROP_S * LOG_HZ, f"{outage} samples recorded during the {DROP_S:g} s outage"
    velocity = [_stamp_s(m) for _, m in _decoded(mcap, VELOCITY, "geometry_msgs/msg/TwistStamped")]
    steps = {round((b - a) * VELOCITY_HZ, 6) for a, b in zip(velocity, velocity[1:])}
    assert len(velocity) > 2 * DROP_S * VELOCITY_HZ and steps == {1.0}, (len(velocity), steps)  # no hole
    estimates = [_stamp_s(m) for _, m in _decoded(mcap, ESTIMATE, "racecar_sim_interfaces/msg/VoltageEstimate")]
    gaps = [b - a for a, b in zip(estimates, estimates[1:])]
    # one every 10 ms of log time (5 ms later where that sample was rejected): a missing one would be a 20 ms gap
    assert len(estimates) > 0.9 * LOG_N / LOG_HZ / 0.01 and max(gaps) < 0.0195, (len(estimates), max(gaps))
    status = [m for _, m in _decoded(mcap, f"{NS}/filter/status", "diagnostic_msgs/msg/DiagnosticArray")]
    final = [s for s in status if {kv.key: kv.value for kv in s.status[0].values}.get("final") == "True"]
    assert final, "filter_node's final status is not in the recording"
    v = {kv.key: kv.value for kv in final[-1].status[0].values}
    counters = {k: int(v[f"battery.{k}"]) for k in ("accepted", "rejected_nan", "rejected_range", "rejected_order",
                                                    "rejected_duplicate", "missing")}
    where = {"received": v["received.battery"], "estimates_from_s": round(estimates[0], 3),
             "estimates_to_s": round(estimates[-1], 3), "log_from_s": 1.0, "log_to_s": (LOG_HZ + LOG_N - 1) / LOG_HZ}
    assert counters == {"accepted": LOG_N - len(LOG_NAN) - len(LOG_RANGE), "rejected_nan": len(LOG_NAN),
                        "rejected_range": len(LOG_RANGE), "rejected_order": 0, "rejected_duplicate": 0,
                        "missing": 0}, (counters, where)


def _descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (children first), from /proc."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop(0)
        try:
            kids = [int(c) for t in os.listdir(f"/proc/{p}/task")
                    for c in Path(f"/proc/{p}/task/{t}/children").read_text().split()]
        except OSError:
            continue
        out += kids
        todo += kids
    return out


def _graph_env_of(pid: int) -> dict | None:
    """ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE of the first process below ``pid`` that has them."""
    for child in _descendants(pid):
        try:
            env = dict(kv.split("=", 1) for kv in Path(f"/proc/{child}/environ").read_text().split("\0") if "=" in kv)
        except OSError:
            continue
        if "ROS_DOMAIN_ID" in env:
            return {k: env.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                            "FASTRTPS_DEFAULT_PROFILES_FILE") if k in env}
    return None


def _until(pred, timeout: float, step: float = 0.1):
    """pred()'s first true value within timeout (s); else its last (false) value. (The agents have
    their own ``until``: they run AGENT, a separate script.)"""
    deadline = time.monotonic() + timeout
    while not (value := pred()) and time.monotonic() < deadline:
        time.sleep(step)
    return value


class GraphLeak(AssertionError):
    """The main job's nodes were seen from the pit namespace."""


#: the main job's replay speed here: its 14 s sample log then takes 140 s, so the job outlives the
#: three privacy checks that share it (at --rate 1 the 0.3 job ended within ~40 s, before the third
#: one; close() interrupts it)
MAIN_JOB_RATE = 0.1


class MainJob:
    """``racecar_sim main-job`` in the car namespace with a user's default environment (no domain, no
    discovery range, no profile set), and a probe on its graph that has seen its suite."""

    STRIP = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY",
             "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")

    def __init__(self, net: TwoHosts, tmp: Path):
        self.net, self.pids = net, set()
        self.env = {k: v for k, v in os.environ.items() if k not in self.STRIP}
        self.job = net.start("car", "main_job", [installed_executable("racecar_sim"), "main-job", "--out", tmp / "out",
                                                 "--rate", str(MAIN_JOB_RATE), "--no-progress"], self.env)
        self.graph = _until(lambda: _graph_env_of(self.job.proc.pid), 120)  # what its nodes were given
        assert self.graph, f"the main job started no node\n{self.job.output()[-3000:]}"
        self.probe = net.agent("car", "job_probe", {**self.env, **self.graph})  # on the job's own graph
        up = self.probe.ask("wait_nodes", names=SUITE_NODES, timeout=180)
        assert up["ok"], (up, self.job.output()[-3000:])
        self.pids.update(_descendants(self.job.proc.pid))

    def check_hidden(self, car_env: dict, pit_env: dict, tag: str) -> None:
        """A participant in the car namespace with ``car_env`` is seen from the pit (with ``pit_env``);
        the job's nodes are not (GraphLeak), over a bounded window after that; the job ran meanwhile."""
        self.net.agent("car", f"car_control_{tag}", car_env)
        pit = self.net.agent("pit", f"pit_laptop_{tag}", pit_env)
        seen = pit.ask("wait_nodes", names=[f"/car_control_{tag}"], timeout=60)
        assert seen["ok"], f"the pit does not see the car namespace's control participant: {seen}"
        # an absence is shown over a bounded window: several participant announcements after the control was seen
        hidden = pit.ask("wait_nodes", names=SUITE_NODES[:1], timeout=5)
        still = self.probe.ask("wait_nodes", names=SUITE_NODES, timeout=60)
        assert still["ok"] and self.job.proc.poll() is None, (still, self.job.output()[-3000:])
        leaked = set(SUITE_NODES + ["/main_job", "/recorder"]) & set(hidden["nodes"])
        if leaked:
            raise GraphLeak(f"the main job's nodes {sorted(leaked)} are visible from the pit ({pit_env['ROS_DOMAIN_ID']}, "
                            f"static peer {pit_env['ROS_STATIC_PEERS']})")

    def close(self):
        self.pids.update(_descendants(self.job.proc.pid))
        self.job.close()  # SIGINT: the job stops its nodes and exits
        for pid in self.pids:  # anything of it still running (started by this test)
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    need_root()
    tmp = tmp_path_factory.mktemp("main_job")
    net = TwoHosts(tmp, f"rm{os.getpid() % 100000}")
    job = None
    try:
        job = MainJob(net, tmp)
        yield job
    finally:
        if job is not None:
            job.close()
        net.close()


def test_the_main_job_defaults_to_localhost_and_a_domain_of_its_own(main_job):
    assert main_job.graph["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST", main_job.graph
    domain = int(main_job.graph["ROS_DOMAIN_ID"])
    assert domain != DOMAIN and not 0 <= domain <= MAX_DOMAIN  # never one a pit-env set-up uses
    profile = Path(main_job.graph["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text()  # what its nodes were given
    assert "<address>127.0.0.1</address>" in profile and "<useBuiltinTransports>false" in profile, profile


def test_a_pit_set_up_with_pit_env_does_not_see_the_main_jobs_suite(main_job):
    """The car runs the main job; a pit laptop set up as the README says (domain 42, the car as its
    static peer) sees a car participant with the same set-up, but nothing of the job."""
    main_job.check_hidden(main_job.net.side_env("car"), main_job.net.side_env("pit"), "team")


def test_the_main_jobs_suite_is_not_visible_even_with_its_domain_id(main_job):
    """LOCALHOST (Jazzy) only limits whom a participant looks for: it still answers unicast discovery
    from a host that has it in ROS_STATIC_PEERS. The job's Fast DDS profile (nodes.infra.delivery, host_only:
    UDP on 127.0.0.1 + shared memory) leaves nothing to answer on the veth: a pit with the job's own
    domain id sees nothing of it."""
    domain = main_job.graph["ROS_DOMAIN_ID"]

    def two_host(side):  # pit-env's settings, but the job's domain (which pit-env refuses: above 101)
        return {**main_job.env, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                "ROS_STATIC_PEERS": PIT_IP if side == "car" else CAR_IP}
    main_job.check_hidden(two_host("car"), two_host("pit"), "job_domain")
