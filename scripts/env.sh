# Source this (bash) after scripts/setup.sh:   source scripts/env.sh
# Gives: the venv (python, colcon, pytest), ROS 2 (the venv's Jazzy wheels, or the apt Jazzy
# that setup.sh used), and the built workspace (install/setup.bash): racecar_sim_ros and
# racecar_sim_interfaces importable, executables in install/racecar_sim_ros/lib/racecar_sim_ros/.
if [ -z "${BASH_VERSION:-}" ]; then
  echo "scripts/env.sh: source it from bash" >&2
  return 1 2>/dev/null || exit 1
fi
_rs_root="$(builtin cd "$(dirname "${BASH_SOURCE[0]}")/.." > /dev/null && pwd)"
if [ ! -x "$_rs_root/.venv/bin/python" ] || [ ! -f "$_rs_root/install/setup.bash" ]; then
  echo "scripts/env.sh: not set up yet, run: bash $_rs_root/scripts/setup.sh" >&2
  unset _rs_root
  return 1 2>/dev/null || exit 1
fi
_rs_mode="$(cat "$_rs_root/.venv/.racecar_mode" 2>/dev/null || echo wheels)"
# Let the wheels' bootstrapper (.pth) compute the library path for this venv.
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
case "$_rs_mode" in
  apt:*)
    # shellcheck disable=SC1090
    . "${_rs_mode#apt:}"
    ;;
  *)
    # The venv is the ROS prefix: ament index, CMake configs and libraries are in its root.
    case ":${AMENT_PREFIX_PATH:-}:" in *":$_rs_root/.venv:"*) ;; *)
      export AMENT_PREFIX_PATH="$_rs_root/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;; esac
    case ":${CMAKE_PREFIX_PATH:-}:" in *":$_rs_root/.venv:"*) ;; *)
      export CMAKE_PREFIX_PATH="$_rs_root/.venv${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}" ;; esac
    ;;
esac
VIRTUAL_ENV_DISABLE_PROMPT="${VIRTUAL_ENV_DISABLE_PROMPT:-1}"
# shellcheck disable=SC1091
. "$_rs_root/.venv/bin/activate"
# shellcheck disable=SC1091
. "$_rs_root/install/setup.bash"
# No `ros2 run` on PyPI: put the package's executables (sim_node, filter_node, optimizer_node,
# suite, racecar_sim) on PATH; `ros2 run racecar_sim_ros X` runs the same files where it exists.
case ":$PATH:" in *":$_rs_root/install/racecar_sim_ros/lib/racecar_sim_ros:"*) ;; *)
  export PATH="$_rs_root/install/racecar_sim_ros/lib/racecar_sim_ros:$PATH" ;; esac
export RACECAR_SIM_ROOT="$_rs_root"
# colcon's hooks leave an empty entry (= current directory) when a variable was empty: drop it.
for _rs_var in LD_LIBRARY_PATH PYTHONPATH AMENT_PREFIX_PATH CMAKE_PREFIX_PATH PATH; do
  _rs_val="$(printf '%s' "${!_rs_var:-}" | tr ':' '\n' | grep -v '^$' | tr '\n' ':')"
  if [ -n "${!_rs_var:-}" ]; then export "$_rs_var=${_rs_val%:}"; fi
done
unset _rs_var _rs_val
unset _rs_root _rs_mode
