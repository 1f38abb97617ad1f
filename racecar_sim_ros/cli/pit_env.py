"""``racecar_sim pit-env``: the shell settings of one side of a two-host set-up (car and pit laptop).

    eval "$(racecar_sim pit-env --side car --peer 192.168.1.30 --domain 42)"   # on the car's computer
    eval "$(racecar_sim pit-env --side pit --peer 192.168.1.20 --domain 42)"   # on the pit laptop

prints ``export`` lines (and shell comments) for a POSIX shell:

* ``ROS_DOMAIN_ID``: the same on both sides; one per team on a shared paddock network (a team's
  participants never even exchange discovery with another domain's);
* ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` and ``unset ROS_LOCALHOST_ONLY`` (which would override
  it): the suite's default for tests and the main job is LOCALHOST, this machine only;
* ``ROS_STATIC_PEERS``: the other host's address, so discovery goes unicast to it and needs no
  multicast (a Wi-Fi access point often drops or rate-limits multicast); both sides name each other;
* the Fast DDS profile of :mod:`racecar_sim_ros.nodes.infra.delivery` (a short participant lease), so
  the other host drops this one a few seconds after the link goes, instead of Fast DDS's 20 s in
  which the car's lossless writers would hold every sample for a pit that is not there. The suite's
  nodes set it themselves; the pit's own tools (Foxglove bridge, rclpy scripts) take it from here.
  A profile already set in the shell is kept (a comment says so).

Domain ids: 0..101. Fast DDS derives its UDP ports from the domain (7400 + 250 x domain + a few per
participant); above 101 they fall into Linux's ephemeral port range (32768-60999), where the kernel
hands the same ports to other programs' connections and discovery fails now and then.
"""
from __future__ import annotations

import ipaddress
import os
import shlex

from racecar_sim_ros.cli.common import Command
from racecar_sim_ros.model.errors import RacecarError

#: the highest domain id whose Fast DDS ports stay below Linux's ephemeral port range (32768)
MAX_DOMAIN = 101
SIDES = ("car", "pit")


class PitEnvError(RacecarError):
    """A bad --peer or --domain (one line: the value and what is allowed)."""


def check_domain(value, what: str = "--domain") -> int:
    """``value`` as a domain id 0..MAX_DOMAIN, else PitEnvError naming it and saying why."""
    try:
        d = int(str(value).strip())
    except ValueError:
        raise PitEnvError(f"{what} {value!r}: not an integer (allowed 0..{MAX_DOMAIN})") from None
    if not 0 <= d <= MAX_DOMAIN:
        raise PitEnvError(f"{what} {value!r}: allowed 0..{MAX_DOMAIN} (Fast DDS on Linux: above {MAX_DOMAIN} its "
                          "ports 7400 + 250 x domain fall into the kernel's ephemeral port range 32768-60999)")
    return d


def check_peer(value: str) -> str:
    """``value`` as the other host's IPv4 address (normalised), else PitEnvError naming it."""
    text = str(value).strip()
    try:
        addr = ipaddress.ip_address(text)
    except ValueError:
        raise PitEnvError(f"--peer {value!r}: not an IPv4 address (give the other host's numeric address, "
                          "e.g. 192.168.1.20; `hostname -I` on that host shows it)") from None
    if addr.version != 4:
        raise PitEnvError(f"--peer {value!r}: an IPv6 address; the suite's Fast DDS transport is UDPv4: give the "
                          "other host's IPv4 address")
    if addr.is_unspecified or addr.is_loopback or addr.is_multicast or text == "255.255.255.255":
        raise PitEnvError(f"--peer {value!r}: not a host's address (loopback, multicast, broadcast or 0.0.0.0); give "
                          "the other host's address on the shared network")
    return str(addr)


def lease_profile() -> str | None:
    """The path of nodes.infra.delivery's short-lease Fast DDS profile (written once into the temp folder),
    or None when the RMW is not Fast DDS or ROS is not importable. Leaves os.environ as it was."""
    try:
        from racecar_sim_ros.nodes.infra.delivery import PROFILE_ENV, use_short_lease
    except ImportError:
        return None
    saved = {v: os.environ.pop(v, None) for v in PROFILE_ENV}
    try:
        return use_short_lease()
    finally:
        for v, old in saved.items():
            os.environ.pop(v, None)
            if old is not None:
                os.environ[v] = old


def env_lines(side: str, peers: list[str], domain: int, environ=None) -> list[str]:
    """The shell lines for ``side`` ('car' or 'pit') talking to ``peers`` on ``domain``."""
    environ = os.environ if environ is None else environ
    other = "pit laptop" if side == "car" else "car"
    lines = [f"# racecar_sim pit-env: the {side} side; the {other} is {', '.join(peers)}; ROS domain {domain}",
             f"export ROS_DOMAIN_ID={domain}",
             "export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET",
             f"export ROS_STATIC_PEERS={shlex.quote(';'.join(peers))}",
             "unset ROS_LOCALHOST_ONLY"]
    lines += _profile_lines(environ)
    lines.append(NEXT[side])
    return lines


#: what to run next on each side (a comment)
NEXT = {"car": "# next: suite (or suite --namespace /car2: one namespace per car of the team)",
        "pit": "# next: racecar_sim service-call /racecar/optimize_gear_ratio "
               "racecar_sim_interfaces/srv/OptimizeGearRatio \"{task: time_to_speed, target: 11.1111}\""}


#: the variables Fast DDS 2.x / 3.x read their XML profile from (as nodes.infra.delivery.PROFILE_ENV)
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def _profile_lines(environ) -> list[str]:
    """The Fast DDS profile exports (or a comment why there are none)."""
    ours = lease_profile()
    mine = next((environ[v] for v in PROFILE_VARS if environ.get(v)), None)
    if mine and mine != ours:
        return [f"# keeping your Fast DDS profile {mine}: give it a participant lease of a few seconds "
                "(see racecar_sim_ros/nodes/infra/delivery.py), or the car holds samples 20 s for a pit that left"]
    if ours is None:
        rmw = environ.get("RMW_IMPLEMENTATION", "")
        why = f"RMW_IMPLEMENTATION={rmw} is not Fast DDS" if rmw else "ROS 2 is not importable here"
        return [f"# no Fast DDS profile: {why}"]
    return [f"export {v}={shlex.quote(ours)}" for v in PROFILE_VARS]


def add_arguments(p) -> None:
    p.add_argument("--side", required=True, choices=SIDES, help="this host: the car's computer (or track-side box "
                   "running the suite) or the pit laptop")
    p.add_argument("--peer", required=True, action="append", metavar="ADDRESS",
                   help="the other host's IPv4 address (repeatable: e.g. two pit laptops)")
    p.add_argument("--domain", metavar="N", help=f"ROS domain id 0..{MAX_DOMAIN}, the same on both sides, one per "
                   "team on a shared network (default: $ROS_DOMAIN_ID, else 0)")


def run(args) -> int:
    """Print the lines; bad input is a PitEnvError (one line, exit 2)."""
    if args.domain is not None:
        domain = check_domain(args.domain)
    elif os.environ.get("ROS_DOMAIN_ID", "").strip():
        domain = check_domain(os.environ["ROS_DOMAIN_ID"], "ROS_DOMAIN_ID")
    else:
        domain = 0
    peers = list(dict.fromkeys(check_peer(p) for p in args.peer))
    print("\n".join(env_lines(args.side, peers, domain)))
    return 0


COMMANDS = [Command("pit-env", "print the shell settings of one side of a two-host set-up (car and pit laptop): "
                    "eval \"$(racecar_sim pit-env --side pit --peer CAR_ADDRESS --domain N)\"", add_arguments, run,
                    description=__doc__)]
