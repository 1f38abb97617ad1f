"""``racecar_sim service-call``: call a ROS service like ``ros2 service call`` (no ros2 CLI needed)."""
from __future__ import annotations

from racecar_sim_ros.cli.common import Command


def add_arguments(p) -> None:
    p.add_argument("service", help="service name, e.g. /racecar/optimize_gear_ratio")
    p.add_argument("type", help="service type, e.g. racecar_sim_interfaces/srv/OptimizeGearRatio")
    p.add_argument("request", nargs="?", default="", help="request fields in YAML, e.g. \"{task: time_to_speed}\"")
    p.add_argument("--timeout-s", type=float, default=60.0, metavar="S", help="give up after this long, s (default 60)")


def run(args) -> int:
    """The request and the response printed as ``ros2 service call`` does. Exit codes: 0 answered,
    1 no answer within ``--timeout-s`` (one line) or an answer with success=false, 2 bad input."""
    import sys

    from racecar_sim_ros.nodes.infra.service_call import call

    try:
        req, res = call(args.service, args.type, args.request, args.timeout_s)
    except TimeoutError as e:  # an OSError, which the CLI answers as bad input (2): no answer is 1
        print(f"racecar_sim service-call: error: {e}", file=sys.stderr)
        return 1
    print(f"requester: making request: {req!r}\n\nresponse:\n{res!r}\n")
    return 0 if getattr(res, "success", True) else 1


COMMANDS = [Command("service-call", "call a ROS service like `ros2 service call` (no ros2 CLI needed)",
                    add_arguments, run)]
