"""suite: start sim_node, filter_node and optimizer_node with one command.

PyPI has no ``ros2 launch``; this is its stand-in (launch/racecar_sim.launch.py is the launch
file for ROS installs that have it). Each node runs in its own child process (a long service
call in one node never blocks the others). Everything from ``--ros-args`` on (e.g.
``--ros-args --params-file my.yaml``) is passed to every node. The nodes and their topics and
services live in ``--namespace`` (default ``/racecar``; ``--ros-args -r __ns:=/car1`` does the
same), so two suites (two cars) share one graph. SIGINT/SIGTERM are forwarded; when one node
exits, the others are stopped. Exit code: 0 if every node exited cleanly; else 1, with a line
that says how each node ended.
"""
import argparse
import os
import signal
import subprocess
import sys
import time

from racecar_sim_ros.logs.topics import NAMESPACE
from racecar_sim_ros.nodes.infra.processes import stop_all

NODES = ('sim_node', 'filter_node', 'optimizer_node')


def launch_nodes(params_file: str = '', namespace: str = NAMESPACE) -> list[dict]:
    """What launch/racecar_sim.launch.py starts: one ``launch_ros.actions.Node`` keyword set per
    node of the suite. A ``params_file`` that is given but missing or not YAML raises
    :class:`~racecar_sim_ros.nodes.infra.runner.StartupError` naming it (``ros2 launch`` then stops with
    that one line instead of starting every node on its defaults)."""
    if params_file:
        from racecar_sim_ros.nodes.infra.runner import check_params_file

        check_params_file(params_file)
    return [dict(package='racecar_sim_ros', executable=name, name=name, namespace=namespace or NAMESPACE,
                 output='screen', parameters=[params_file] if params_file else []) for name in NODES]


def _child_setup():
    """In the child: own process group (a terminal Ctrl-C reaches the nodes once, through
    the suite, not twice); SIGINT/SIGTERM blocked until the node's run_node() has installed
    its handlers (a stop during start-up is then handled, not fatal); on Linux, SIGTERM when
    the suite dies."""
    os.setpgrp()
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:
        pass


def namespace_args(parser, namespace, node_args) -> list:
    """The ``--ros-args -r __ns:=NS`` to add (none when the ROS arguments remap __ns themselves)."""
    remapped = any('__ns:=' in a for a in node_args)
    if remapped and namespace is not None:
        parser.error('--namespace and a __ns remap in --ros-args: give one of them')
    if remapped:
        return []
    ns = '/' + (namespace if namespace is not None else NAMESPACE).strip('/')
    return ['--ros-args', '-r', f'__ns:={ns}']


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog='suite', description='Start sim_node, filter_node and optimizer_node.')
    parser.add_argument('--only', default=','.join(NODES),
                        help='comma-separated subset of %s (default: all)' % ', '.join(NODES))
    parser.add_argument('--namespace', metavar='NS',
                        help=f'namespace of the nodes, their topics and services (default {NAMESPACE}; '
                             'the same as --ros-args -r __ns:=NS)')
    parser.epilog = 'Everything from --ros-args on is passed to every node.'
    argv = list(sys.argv[1:] if argv is None else argv)
    cut = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    args, node_args = parser.parse_args(argv[:cut]), argv[cut:]
    names = [n.strip() for n in args.only.split(',') if n.strip()]
    unknown = [n for n in names if n not in NODES]
    if unknown or not names:
        parser.error(f'--only: unknown node(s) {unknown}; allowed: {", ".join(NODES)}')
    node_args += namespace_args(parser, args.namespace, node_args)

    procs = {}
    stopping = []

    def on_signal(signum, _frame):
        stopping.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for name in names:
            procs[name] = subprocess.Popen(
                [sys.executable, '-m', f'racecar_sim_ros.nodes.{name}', *node_args],
                preexec_fn=_child_setup)
        while not stopping and all(p.poll() is None for p in procs.values()):
            time.sleep(0.1)
        if not stopping:
            for name, proc in procs.items():
                if proc.poll() is not None:
                    print(f'suite: {name} exited with code {proc.returncode}; stopping the others',
                          file=sys.stderr)
        ended = dict(zip(procs, stop_all(procs.values(), 10.0, signal.SIGTERM if stopping and stopping[0] ==
                                          signal.SIGTERM else signal.SIGINT)))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        stop_all(procs.values(), 1.0, signal.SIGKILL)
    if all(p.returncode == 0 for p in procs.values()):
        return 0
    # which child made the exit code 1, and how each ended (a signal shows as "killed by")
    print('suite: exit code 1: ' + '; '.join(f'{name} {ended[name]}' for name in procs), file=sys.stderr)
    return 1


if __name__ == '__main__':
    sys.exit(main())
