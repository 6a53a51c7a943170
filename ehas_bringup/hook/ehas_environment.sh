# ehas_bringup colcon environment hook (hand-written, not generated): listed in ../colcon.pkg ("hooks") and
# installed to share/ehas_bringup/hook/ by setup.py. `source ros_ws/install/setup.bash` sources it with
# COLCON_CURRENT_PREFIX set to this package's install prefix.
#
# It chains the Python environment the workspace was built with (the project's .venv, which holds the
# ros-jazzy-* wheels and their ament index) as an underlay prefix, as ./ehas does: AMENT_PREFIX_PATH
# gets the environment appended, PATH gets its bin/ prepended (so `ros2`, where installed there, and the
# environment's python3 are found), LD_LIBRARY_PATH its ROS libraries, and ROS_DISTRO / ROS_VERSION / ROS_PYTHON_VERSION are set as
# /opt/ros/jazzy/setup.bash would set them. The environment is the interpreter of the package's
# executables (their #! line), so a build by another environment (EHAS_VENV, a full ROS install with
# the system python) is followed; nothing is chained when that interpreter is not a virtual environment.
# POSIX sh: sourced by setup.sh, setup.bash and setup.zsh alike.

_ehas_exe="$COLCON_CURRENT_PREFIX/lib/ehas_bringup/recorder"
_ehas_venv=""
if [ -f "$_ehas_exe" ]; then
  IFS= read -r _ehas_shebang < "$_ehas_exe" || true
  case "$_ehas_shebang" in
    '#!'*)
      _ehas_python="${_ehas_shebang#\#!}"
      _ehas_python="${_ehas_python%% *}"
      _ehas_venv="$(dirname "$(dirname "$_ehas_python")")"
      ;;
  esac
fi
if [ -n "$_ehas_venv" ] && [ -f "$_ehas_venv/pyvenv.cfg" ]; then
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$_ehas_venv:"*) ;;
    *) # (colcon's own hooks may leave a trailing separator here; it drops it after the last hook)
       AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH%:}"
       AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:+$AMENT_PREFIX_PATH:}$_ehas_venv"; export AMENT_PREFIX_PATH ;;
  esac
  case ":${PATH:-}:" in
    *":$_ehas_venv/bin:"*) ;;
    *) PATH="$_ehas_venv/bin${PATH:+:$PATH}"; export PATH ;;
  esac
  # the shared libraries of the ros-jazzy-* wheels, for any process of this shell (the wheels' own
  # bootstrapper sets them only in a process of the environment's python, by re-executing it)
  for _ehas_d in "$_ehas_venv/lib" "$_ehas_venv"/lib/python*/site-packages/ros_*.libs; do
    [ -d "$_ehas_d" ] || continue
    case ":${LD_LIBRARY_PATH:-}:" in
      *":$_ehas_d:"*) ;;
      *) LD_LIBRARY_PATH="$_ehas_d${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"; export LD_LIBRARY_PATH ;;
    esac
  done
  : "${ROS_DISTRO:=jazzy}" "${ROS_VERSION:=2}" "${ROS_PYTHON_VERSION:=3}"
  : "${ROS_AUTOMATIC_DISCOVERY_RANGE:=LOCALHOST}"
  export ROS_DISTRO ROS_VERSION ROS_PYTHON_VERSION ROS_AUTOMATIC_DISCOVERY_RANGE
fi
unset _ehas_exe _ehas_venv _ehas_shebang _ehas_python _ehas_d
