# Sourced by launch_scripts/test and .ci/run: the system packages the test suite needs
# (network namespaces, a virtual display for the viewer test, EGL for offscreen video, and
# Debian's own ROS 1: rosmaster, rospy, rostopic, rosnode, rosbag, the message packages).
# Missing ones are installed when this runs as root with apt-get; otherwise it stops and names
# them, so that no test is quietly skipped for want of them (issue 15.5).
#   REEMC_SKIP_SYSDEPS=1  do not check (the tests that need a missing package then fail)
reemc_sysdeps() {
  [[ "${REEMC_SKIP_SYSDEPS:-0}" == 1 ]] && return 0
  local need=()
  command -v ip >/dev/null || need+=(iproute2)
  command -v unshare >/dev/null || need+=(util-linux)
  command -v xvfb-run >/dev/null || need+=(xvfb)
  command -v xauth >/dev/null || need+=(xauth)
  if command -v dpkg >/dev/null; then
    dpkg -s libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null 2>&1 \
      || need+=(libegl1 libegl-mesa0 libgl1-mesa-dri)
  elif ! ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1'; then
    need+=(libegl1 libegl-mesa0 libgl1-mesa-dri)
  fi
  # ROS 1 from Debian's own packages (issue 32): the ROS 1 tests start a real rosmaster and run
  # rostopic, rosnode and rosbag; the venv imports rospy, genpy, rosbag and the messages through
  # sim_bridge/sim_bridge/ros1.py, whose APT_PACKAGES is this list (a test holds them equal)
  local ros1=(
    ros-core python3-rosmaster python3-rospy python3-rostopic python3-rosnode python3-rosbag
    python3-rosgraph python3-genpy
    python3-std-msgs python3-sensor-msgs python3-geometry-msgs python3-trajectory-msgs
    python3-nav-msgs python3-rosgraph-msgs
    ros-std-msgs ros-sensor-msgs ros-geometry-msgs ros-trajectory-msgs ros-nav-msgs
    ros-rosgraph-msgs
  )
  local pkg
  if command -v dpkg-query >/dev/null; then
    for pkg in "${ros1[@]}"; do
      [[ "$(dpkg-query -W -f='${db:Status-Abbrev}' "$pkg" 2>/dev/null)" == ii* ]] || need+=("$pkg")
    done
  elif ! command -v rosmaster >/dev/null; then
    need+=("${ros1[@]}")
  fi
  [[ ${#need[@]} -eq 0 ]] && return 0
  if [[ "$(id -u)" == 0 ]] && command -v apt-get >/dev/null; then
    printf '[setup] installing system packages: %s\n' "${need[*]}" >&2
    local aptlog
    aptlog=$(mktemp /tmp/reemc-apt.XXXXXX.log)
    if ! { DEBIAN_FRONTEND=noninteractive apt-get update -qq \
        && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
          "${need[@]}"; } >"$aptlog" 2>&1; then
      tail -n 20 "$aptlog" >&2
      echo "apt-get could not install: ${need[*]} (log: $aptlog)" >&2
      exit 1
    fi
  else
    echo "missing system packages: ${need[*]}" >&2
    echo "  install them (sudo apt-get install --no-install-recommends ${need[*]}), or set" >&2
    echo "  REEMC_SKIP_SYSDEPS=1 to run anyway: the tests that need them will then fail" >&2
    exit 1
  fi
}
