#!/usr/bin/env bash
# The project's test command (README): set up (idempotent), then run pytest over test/ in the
# built environment on a private ROS graph. Extra arguments are passed to pytest, e.g.
#   bash scripts/test.sh -k roundtrip -x
# Exit code: pytest's, except that "no tests collected" (pytest exit 5) is a failure too.
# RACECAR_SKIP_SETUP=1 skips the set-up step (when you know it is done).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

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

cd "$ROOT"
set +e
python -m pytest test "$@"
rc=$?
set -e
if [[ $rc -eq 5 ]]; then
  echo "test.sh: pytest collected no tests (exit 5): failing" >&2
  exit 1
fi
exit $rc
