#!/usr/bin/env bash
# Set up racecar_sim_ros from nothing, idempotently:
#   1. check the prerequisites (Python 3.10-3.13 with venv, C/C++ compiler, cmake >= 3.21, make);
#   2. create .venv in the repository (if absent) and install requirements.txt into it
#      (only when requirements.txt or the interpreter changed: stamp file in .venv);
#   3. build msg_defs/ (racecar_sim_interfaces) and the repo root (racecar_sim_ros) with colcon
#      into build/ install/ log/ (only when the build inputs changed: stamp file in build/);
#   4. fill numba's on-disk cache of the model's compiled kernels (only when it is missing or stale).
# Afterwards: `source scripts/env.sh`.
#
# ROS source: if /opt/ros/jazzy/setup.bash exists (apt-installed Jazzy) it is used and the
# ros-jazzy-* wheels are not installed; otherwise ROS 2 Jazzy comes from PyPI wheels in .venv.
#
# Environment:
#   PYTHON=/path/to/python3     interpreter for the venv (default: python3; /usr/bin/python3 with apt ROS)
#   CC, CXX                     C / C++ compiler to check (default: gcc/cc, g++/c++ from PATH)
#   RACECAR_ROS_SETUP=FILE|none ROS setup file to use (default /opt/ros/jazzy/setup.bash if present;
#                               "none" forces the PyPI wheels)
#   RACECAR_FORCE_BUILD=1       run colcon even if nothing changed
#   RACECAR_CHECK_ONLY=1        only run the prerequisite checks (also: --check)
#
# The checks use bash builtins and the tools they check only, so they are testable with a
# reduced PATH or fake tools (see test/project/test_setup_checks.py).
set -euo pipefail

case "${1:-}" in
  --check) RACECAR_CHECK_ONLY=1 ;;
  "") ;;
  -h|--help) sed -n '2,23p' "${BASH_SOURCE[0]}"; exit 0 ;;
  *) echo "setup.sh: unknown argument '$1' (use --check or --help)" >&2; exit 2 ;;
esac

_here="${BASH_SOURCE[0]%/*}"
[[ "$_here" == "${BASH_SOURCE[0]}" ]] && _here=.
ROOT="$(cd "$_here/.." && pwd)"
VENV="$ROOT/.venv"

say() { printf 'setup.sh: %s\n' "$*"; }
missing=()
miss() { missing+=("$*"); }

# --- which ROS ------------------------------------------------------------------------------
ROS_SETUP="${RACECAR_ROS_SETUP:-}"
if [[ -z "$ROS_SETUP" && -f /opt/ros/jazzy/setup.bash ]]; then
  ROS_SETUP=/opt/ros/jazzy/setup.bash
fi
[[ "$ROS_SETUP" == none ]] && ROS_SETUP=""
if [[ -n "$ROS_SETUP" ]]; then
  [[ -f "$ROS_SETUP" ]] || { say "RACECAR_ROS_SETUP=$ROS_SETUP does not exist (use a ROS setup.bash, or none for the PyPI wheels)" >&2; exit 1; }
  MODE="apt:$ROS_SETUP"
  PY="${PYTHON:-/usr/bin/python3}"
else
  MODE="wheels"
  PY="${PYTHON:-python3}"
fi

# --- checks -------------------------------------------------------------------------------
# Python 3.10-3.13 (the ROS 2 Jazzy wheels exist for CPython 3.10-3.13).
py_hint="install a CPython 3.10-3.13 (Debian 12: 'apt-get install python3 python3-venv' gives 3.11; \
or pyenv/uv) and/or point PYTHON=/path/to/python3.X at it"
if ! command -v "$PY" >/dev/null 2>&1; then
  miss "Python: '$PY' not found. $py_hint"
else
  py_ver="$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null || true)"
  if [[ ! "$py_ver" =~ ^([0-9]+)\.([0-9]+)$ ]]; then
    miss "Python: '$PY' does not run as a Python interpreter (got '${py_ver}'). $py_hint"
  else
    py_major=${BASH_REMATCH[1]}; py_minor=${BASH_REMATCH[2]}
    if (( py_major != 3 || py_minor < 10 || py_minor > 13 )); then
      miss "Python: '$PY' is Python $py_ver; Python 3.10-3.13 is required. $py_hint"
    elif ! "$PY" -c 'import venv, ensurepip' >/dev/null 2>&1; then
      miss "Python venv: '$PY' ($py_ver) lacks the venv/ensurepip modules. \
Debian/Ubuntu: 'apt-get install python3-venv' (or python$py_ver-venv)"
    fi
  fi
fi

# C and C++ compiler (the interface package generates and compiles C/C++ type support).
cc_hint="Debian/Ubuntu: 'apt-get install build-essential' (gcc, g++, make); or set CC=/path/to/cc CXX=/path/to/c++"
find_tool() {  # first of the candidates found in PATH (or the given absolute path)
  local t
  for t in "$@"; do
    if [[ -n "$t" ]] && command -v "$t" >/dev/null 2>&1; then command -v "$t"; return 0; fi
  done
  return 1
}
if [[ -n "${CC:-}" ]]; then cc_bin="$(find_tool "$CC" || true)"; else cc_bin="$(find_tool gcc cc clang || true)"; fi
if [[ -n "${CXX:-}" ]]; then cxx_bin="$(find_tool "$CXX" || true)"; else cxx_bin="$(find_tool g++ c++ clang++ || true)"; fi
if [[ -z "$cc_bin" ]]; then
  miss "C compiler: ${CC:-none of gcc, cc, clang} found in PATH. $cc_hint"
elif ! "$cc_bin" -x c -o /dev/null - <<<'int main(void){return 0;}' >/dev/null 2>&1; then
  miss "C compiler: '$cc_bin' cannot compile a trivial program. $cc_hint"
fi
if [[ -z "$cxx_bin" ]]; then
  miss "C++ compiler: ${CXX:-none of g++, c++, clang++} found in PATH. $cc_hint"
elif ! "$cxx_bin" -x c++ -o /dev/null - <<<'int main(){return 0;}' >/dev/null 2>&1; then
  miss "C++ compiler: '$cxx_bin' cannot compile a trivial program. $cc_hint"
fi

# cmake >= 3.21 (msg_defs/CMakeLists.txt needs the IMPORTED_TARGETS directory property), make.
cmake_hint="Debian 12: 'apt-get install cmake' (3.25); elsewhere a cmake >= 3.21 from cmake.org or 'pip install cmake'"
if ! command -v cmake >/dev/null 2>&1; then
  miss "cmake: not found in PATH. $cmake_hint"
else
  cmake_out="$(cmake --version 2>/dev/null || true)"
  if [[ "$cmake_out" =~ version\ ([0-9]+)\.([0-9]+) ]]; then
    cm_major=${BASH_REMATCH[1]}; cm_minor=${BASH_REMATCH[2]}
    if (( cm_major < 3 || (cm_major == 3 && cm_minor < 21) )); then
      miss "cmake: version $cm_major.$cm_minor found, >= 3.21 required. $cmake_hint"
    fi
  else
    miss "cmake: 'cmake --version' did not report a version. $cmake_hint"
  fi
fi
if ! command -v make >/dev/null 2>&1; then
  miss "make: not found in PATH (CMake's default generator). Debian/Ubuntu: 'apt-get install make' (part of build-essential)"
fi

if (( ${#missing[@]} )); then
  say "cannot set up racecar_sim_ros, missing prerequisites:" >&2
  for m in "${missing[@]}"; do printf '  - %s\n' "$m" >&2; done
  exit 1
fi
say "prerequisites ok: Python $py_ver ($PY), CC $cc_bin, CXX $cxx_bin, cmake $cm_major.$cm_minor, ROS: $MODE"
[[ "${RACECAR_CHECK_ONLY:-0}" == 1 ]] && exit 0

# --- environment hygiene -----------------------------------------------------------------
# Variables from another workspace / venv would leak into the build. The wheels' bootstrapper
# (.pth) re-executes Python once unless _ROS_WHEELS_BOOTSTRAP_COMPLETE is set: unset it so the
# library path is computed for *this* venv.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE PYTHONPATH AMENT_PREFIX_PATH CMAKE_PREFIX_PATH \
      COLCON_PREFIX_PATH PYTHONHOME VIRTUAL_ENV
cd "$ROOT"

# --- venv + pinned requirements ----------------------------------------------------------
py_real="$("$PY" -c 'import os, sys; print(os.path.realpath(sys.executable))')"
if [[ -x "$VENV/bin/python" ]]; then
  venv_ver="$("$VENV/bin/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null || true)"
  venv_mode="$(cat "$VENV/.racecar_mode" 2>/dev/null || echo "$MODE")"
  if [[ "$venv_ver" != "$py_ver" ]]; then
    say ".venv has Python '${venv_ver:-broken}', wanted $py_ver: recreating it"
    rm -rf "$VENV"
  elif [[ "$venv_mode" != "$MODE" ]]; then
    # the wheels' rclpy must not shadow an apt ROS (and the other way round)
    say ".venv was made for ROS from '$venv_mode', now '$MODE': recreating it"
    rm -rf "$VENV"
  fi
fi
if [[ ! -x "$VENV/bin/python" ]]; then
  say "creating .venv with $py_real"
  venv_opts=()
  # with an apt-installed ROS, its Python packages live in the system site-packages
  [[ "$MODE" == apt:* ]] && venv_opts+=(--system-site-packages)
  "$PY" -m venv "${venv_opts[@]}" "$VENV"
  printf '%s\n' "$MODE" > "$VENV/.racecar_mode"
fi

req_file="$ROOT/requirements.txt"
req_stamp="$VENV/.racecar_requirements.stamp"
req_hash="$("$PY" - "$req_file" "$MODE" "$py_real" <<'EOF'
import hashlib, sys
h = hashlib.sha256(open(sys.argv[1], 'rb').read())
h.update(('\0' + sys.argv[2] + '\0' + sys.argv[3]).encode())
print(h.hexdigest())
EOF
)"
if [[ -f "$req_stamp" && "$(<"$req_stamp")" == "$req_hash" ]]; then
  say "requirements up to date (stamp matches), not reinstalling"
else
  reqs="$req_file"
  if [[ "$MODE" == apt:* ]]; then
    # ROS itself comes from apt: install everything but the ros-jazzy-* wheels
    reqs="$VENV/requirements.no-ros.txt"
    grep -v -E '^[[:space:]]*ros-jazzy-' "$req_file" > "$reqs"
  fi
  say "installing pinned requirements into .venv (first run: ~1-2 min)"
  "$VENV/bin/python" -m pip install --disable-pip-version-check --no-input --progress-bar off \
    -q -r "$reqs"
  printf '%s\n' "$req_hash" > "$req_stamp"
fi

# --- build with colcon ---------------------------------------------------------------------
colcon_args=(build --symlink-install --build-base "$ROOT/build" --install-base "$ROOT/install"
             --paths "$ROOT" "$ROOT/msg_defs")
if [[ "$MODE" == apt:* ]]; then
  set +u; source "$ROS_SETUP"; set -u
  colcon_args+=(--cmake-args -DBUILD_TESTING=OFF)
else
  # the venv is the ROS prefix (share/, lib/, include/ and the ament index are in its root)
  export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
  colcon_args+=(--cmake-args "-DPython3_EXECUTABLE=$VENV/bin/python" -DBUILD_TESTING=OFF)
fi
export PATH="$VENV/bin:$PATH"

build_stamp="$ROOT/build/.racecar_build.stamp"
build_hash="$("$VENV/bin/python" - "$ROOT" "$req_hash" "${colcon_args[*]}" <<'EOF'
import hashlib, os, sys
root = sys.argv[1]
h = hashlib.sha256('\0'.join(sys.argv[2:]).encode())
# inputs whose change needs colcon (Python sources are symlinked: edits need no rebuild;
# new modules/subpackages are picked up too since the package directory itself is linked)
items = ['package.xml', 'setup.py', 'setup.cfg', 'resource', 'msg_defs', 'config', 'launch']
for item in items:
    top = os.path.join(root, item)
    paths = [top] if os.path.isfile(top) else sorted(
        os.path.join(d, f) for d, _, fs in os.walk(top) for f in fs)
    for p in paths:
        h.update(os.path.relpath(p, root).encode() + b'\0')
        with open(p, 'rb') as fh:
            h.update(hashlib.sha256(fh.read()).digest())
print(h.hexdigest())
EOF
)"
installed_ok=1
for f in install/setup.bash \
         install/racecar_sim_ros/share/ament_index/resource_index/packages/racecar_sim_ros \
         install/racecar_sim_interfaces/share/ament_index/resource_index/packages/racecar_sim_interfaces \
         install/racecar_sim_ros/lib/racecar_sim_ros/sim_node; do
  [[ -e "$ROOT/$f" ]] || installed_ok=0
done
if [[ "${RACECAR_FORCE_BUILD:-0}" != 1 && $installed_ok == 1 && -f "$build_stamp" \
      && "$(<"$build_stamp")" == "$build_hash" ]]; then
  say "build up to date (stamp matches), not rebuilding (RACECAR_FORCE_BUILD=1 forces colcon)"
else
  say "building with colcon (${MODE}; the warning that the venv has no local_setup.* is expected)"
  rm -f "$build_stamp"
  # a build from the other ROS source (wheels vs apt) would keep stale CMake caches
  if [[ -f "$ROOT/build/.racecar_mode" && "$(<"$ROOT/build/.racecar_mode")" != "$MODE" ]]; then
    say "previous build used $(<"$ROOT/build/.racecar_mode"): removing build/ install/ log/"
    rm -rf "$ROOT/build" "$ROOT/install" "$ROOT/log"
  fi
  colcon --log-base "$ROOT/log" "${colcon_args[@]}"
  printf '%s\n' "$MODE" > "$ROOT/build/.racecar_mode"
  printf '%s\n' "$build_hash" > "$build_stamp"
fi
printf '%s\n' "$MODE" > "$VENV/.racecar_mode"

# --- numba's on-disk cache of the compiled kernels ---------------------------------------
# The model's kernels compile with cache=True into racecar_sim_ros/model/__pycache__ (or under
# NUMBA_CACHE_DIR); model/jitcache.py empties it when any kernel source changed.
# Filled here (one short run, a serial and a parallel batch, the filter node's screen and the
# optimizer node's default request: ~1-2 min the first time), so a node's first request after a
# start only loads machine code. Again only when a kernel source, numba or the interpreter
# changed (stamp in build/), or the cache files are gone.
numba_stamp="$ROOT/build/.racecar_numba.stamp"
numba_info="$(cd "$ROOT" && "$VENV/bin/python" -c '
import hashlib, sys
from racecar_sim_ros.model import jitcache
print(hashlib.sha256(repr((jitcache.kernel_hash(), sys.version, sys.executable)).encode()).hexdigest())
print(jitcache.CACHE_DIR)')"
numba_hash="${numba_info%%$'\n'*}"
numba_dir="${numba_info#*$'\n'}"
# folders of the 0.3 development cache layout (numba-<hash>) are dead weight
rm -rf "$ROOT"/racecar_sim_ros/model/__pycache__/numba-*
numba_cached=0
if compgen -G "$numba_dir/kernel.*.nbi" >/dev/null || compgen -G "$numba_dir/*/kernel.*.nbi" >/dev/null; then
  numba_cached=1
fi
if [[ $numba_cached == 1 && -f "$numba_stamp" && "$(<"$numba_stamp")" == "$numba_hash" ]]; then
  say "numba cache up to date (stamp matches), not recompiling the kernels"
else
  say "compiling the model's kernels into numba's cache (first time ~1-2 min)"
  rm -f "$numba_stamp"
  if warm_out="$(set +eu; source "$ROOT/scripts/env.sh" >/dev/null 2>&1 && python -c '
from racecar_sim_ros.nodes.infra.runner import warm_up_kernels
print(f"in {warm_up_kernels(paths=True):.1f} s")' 2>&1)"; then
    printf '%s\n' "$numba_hash" > "$numba_stamp"
    say "numba cache filled (${warm_out##*$'\n'})"
  else
    say "warning: could not fill numba's cache (each node compiles at its first request): ${warm_out##*$'\n'}" >&2
  fi
fi
# --- byte code of the package ------------------------------------------------------------
# Every node, the replay and the recorder are processes of their own; each would compile the
# package's sources again at its start when no byte code is on disk (PYTHONDONTWRITEBYTECODE=1,
# set on some machines and CI images, keeps Python from writing it; it still reads it). A main job
# starts seven: about 2 s of CPU on two cores. compileall writes it regardless, and only for
# sources newer than their byte code (~0.3 s when up to date).
"$VENV/bin/python" -m compileall -q "$ROOT/racecar_sim_ros" "$ROOT/install" >/dev/null \
  || say "warning: could not write the package's byte code (each process compiles it at start)" >&2
say "done in ${SECONDS}s. Environment: source scripts/env.sh"
