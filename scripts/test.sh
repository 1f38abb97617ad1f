#!/usr/bin/env bash
# The project's test command (README): set up (idempotent), then run pytest over test/ in the
# built environment on a private ROS graph. Extra arguments are passed to pytest, e.g.
#   bash scripts/test.sh -k roundtrip -x
#   bash scripts/test.sh test/logs/test_mcap.py -x      (a path: only what it names)
# Exit code: pytest's, except that "no tests collected" (pytest exit 5) is a failure too.
# RACECAR_SKIP_SETUP=1 skips the set-up step (when you know it is done).
#
# Under load: RACECAR_TEST_BUSY=N (or `--busy N`, taken out before the rest goes to pytest) starts
# N CPU-burning loops beside the suite, e.g. `RACECAR_TEST_BUSY=2 bash .ci/run` or
#   bash scripts/test.sh --busy 2 -x -q
# The tests wait for events, not wall time, so they must pass like that. The loops are plain
# processes (sh), printed with their PIDs, killed by PID when pytest ends (pass, failure, Ctrl-C);
# each one also ends by itself once this script is gone (killed hard).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

busy="${RACECAR_TEST_BUSY:-0}"
pytest_args=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --busy) [[ $# -ge 2 ]] || { echo "test.sh: --busy needs a number of loops, e.g. --busy 2" >&2; exit 2; }
            busy="$2"; shift 2 ;;
    --busy=*) busy="${1#--busy=}"; shift ;;
    --) pytest_args+=("$@"); break ;;  # the rest is pytest's, untouched
    *) pytest_args+=("$1"); shift ;;
  esac
done
if ! [[ "$busy" =~ ^[0-9]+$ ]] || (( busy > 64 )); then
  echo "test.sh: busy loops (RACECAR_TEST_BUSY / --busy) = '$busy': must be a whole number 0..64" >&2
  exit 2
fi

if [[ "${RACECAR_SKIP_SETUP:-0}" != 1 ]]; then
  bash "$ROOT/scripts/setup.sh"
fi

set +u
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
set -u

# Keep the test graph private: this host only, and a domain id chosen per run (1..100) so two
# test runs, or a demo running on the default domain 0, never see each other's topics.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_STATIC_PEERS ROS_LOCALHOST_ONLY
export ROS_DOMAIN_ID="${RACECAR_TEST_DOMAIN_ID:-$(( (RANDOM + $$) % 100 + 1 ))}"
# generated messages check field types and ranges on assignment (off by default since Jazzy)
export ROS_PYTHON_CHECK_FIELDS="${ROS_PYTHON_CHECK_FIELDS:-1}"
echo "test.sh: ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"

# The busy loops: count to 100000, check that this script still runs, again. Killed by PID below.
busy_pids=()
stop_busy() {
  if [[ ${#busy_pids[@]} -gt 0 ]]; then
    kill "${busy_pids[@]}" 2>/dev/null || true
    wait "${busy_pids[@]}" 2>/dev/null || true
    echo "test.sh: busy loops stopped (PIDs ${busy_pids[*]})"
    busy_pids=()
  fi
}
trap stop_busy EXIT
trap 'stop_busy; exit 130' INT
trap 'stop_busy; exit 143' TERM
for (( i = 0; i < busy; i++ )); do
  sh -c 'while kill -0 "$1" 2>/dev/null; do i=0; while [ "$i" -lt 100000 ]; do i=$((i + 1)); done; done' \
    racecar-test-busy "$$" &
  busy_pids+=("$!")
done
if [[ $busy -gt 0 ]]; then
  echo "test.sh: $busy busy loops running beside the tests (PIDs ${busy_pids[*]})"
fi
export RACECAR_TEST_BUSY_PIDS="${busy_pids[*]}"

cd "$ROOT"
# `bash scripts/test.sh test/test_x.py::name` runs what it names; without a path, the whole of test/
targets=(test)
for a in "${pytest_args[@]}"; do
  [[ "$a" != -* && -e "${a%%::*}" ]] && { targets=(); break; }
done
set +e
python -m pytest "${targets[@]}" "${pytest_args[@]}"
rc=$?
set -e
stop_busy
if [[ $rc -eq 5 ]]; then
  echo "test.sh: pytest collected no tests (exit 5): failing" >&2
  exit 1
fi
exit $rc
