#!/usr/bin/env bash
# The project's main job (the README's first command): set up (or reuse) the environment, then
# run the whole pit workflow on the built-in default car and the shipped sample log:
#   node suite + recorder -> replay of data/sample_voltage_log.mcap -> filtering process with the
#   measured voltage -> best gear ratio and sprocket pair for 0->40 km/h and 100 m -> one MCAP and
#   a report folder (out/main_job/report.md with tables and PNG plots).
# Extra arguments go to `racecar_sim main-job` (e.g. --log my_log.mcap --car my_car.yaml --out DIR).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$ROOT/scripts/setup.sh"
set +u
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"
set -u
cd "$ROOT"
exec racecar_sim main-job "$@"
