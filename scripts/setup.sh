#!/usr/bin/env bash
# Set up etoc: .venv (Python 3.11, pinned requirements.txt), the CMake path fix the ROS
# wheels need, and the etoc_msgs interface package built by colcon in ros_ws/.
# Idempotent: a second run with nothing changed only checks stamps and exits.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
log="$root/ros_ws/log/setup.log"

die() { echo "setup.sh: $*" >&2; exit 2; }

python_bin="${ETOC_PYTHON:-$(command -v python3.11 || true)}"
[ -n "$python_bin" ] || die "missing system tool: python3.11 (install Python 3.11 or set ETOC_PYTHON)"
for tool in cmake cc c++ make; do
  command -v "$tool" >/dev/null 2>&1 || die "missing system tool: $tool (e.g. apt-get install cmake build-essential)"
done

# The installer: uv, pinned in requirements.txt and installed by pip, took 31 s for the
# pinned set on a fresh clone where pip took about 150 s (2026-12-25, this machine, both
# with bytecode compiled). uv does not read pip's configuration (pip.conf, PIP_*): where uv
# cannot be had or fails (an index only pip is configured for, say) pip does it, as before,
# and the log says so. ETOC_INSTALLER=pip chooses pip.
install() {  # install PIP-ARGS...: into .venv, by uv if it works, else by pip
  local uv="$venv/bin/uv"
  if [ "${ETOC_INSTALLER:-uv}" = uv ] && { [ -x "$uv" ] || "$venv/bin/python" -m pip install \
      --disable-pip-version-check -q "$(grep -E '^uv==' requirements.txt)" >>"$log" 2>&1; }; then
    "$uv" pip install --python "$venv/bin/python" --compile-bytecode -q "$@" >>"$log" 2>&1 && return 0
    echo "setup.sh: uv pip install $* failed; pip installs instead" >>"$log"
  fi
  "$venv/bin/python" -m pip install --disable-pip-version-check -q "$@" >>"$log" 2>&1
}

hash_of() { cat "$@" | sha256sum | cut -d' ' -f1; }
req_hash=$(hash_of requirements.txt pyproject.toml)
build_hash=$(hash_of etoc_msgs_schema/msg/*.msg ros_ws/src/etoc_msgs/CMakeLists.txt ros_ws/src/etoc_msgs/package.xml requirements.txt)
did=()

if [ ! -x "$venv/bin/python" ]; then
  "$python_bin" -m venv "$venv"
  did+=("created .venv")
fi
if [ "$(cat "$venv/.etoc-requirements" 2>/dev/null)" != "$req_hash" ]; then
  mkdir -p "$(dirname "$log")"
  : >"$log"
  install -r requirements.txt || { tail -5 "$log" >&2; die "installing requirements.txt failed (full log: $log)"; }
  install --no-deps -e . || { tail -5 "$log" >&2; die "installing etoc itself (-e .) failed (full log: $log)"; }
  # The project's own modules, compiled once: an editable install leaves them to each
  # process, and with PYTHONDONTWRITEBYTECODE set (this machine's environment, and CI's)
  # every process compiled them again (a supervisor's imports: 2.0 -> 1.7 s). A module
  # edited later is compiled from source again, as before.
  "$venv/bin/python" -m compileall -q etoc_agent etoc_plant_sim etoc_msgs_schema >>"$log" 2>&1 \
    || { tail -5 "$log" >&2; die "compileall of the project's modules failed (full log: $log)"; }
  # The wheels' exported CMake targets name the include paths of the machine they were
  # built on; point them at this interpreter's
  # (docs/design.md#the-environment-ros-2-from-wheels).
  py_inc=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
  np_inc=$("$venv/bin/python" -c 'import numpy; print(numpy.get_include())')
  { grep -rlZ '/opt/python/cp311-cp311' --include='*.cmake' "$venv/share" 2>/dev/null || true; } \
    | xargs -0 -r sed -i \
        -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$np_inc#g" \
        -e "s#/opt/python/cp311-cp311/include/python3.11#$py_inc#g"
  echo "$req_hash" >"$venv/.etoc-requirements"
  rm -f "$root/ros_ws/install/.etoc-build"
  did+=("installed requirements.txt")
fi

if [ "$(cat "$root/ros_ws/install/.etoc-build" 2>/dev/null)" != "$build_hash" ]; then
  mkdir -p "$(dirname "$log")"
  (
    cd "$root/ros_ws"
    # shellcheck disable=SC1091
    source "$venv/bin/activate"
    export AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv"
    colcon --log-base log build --base-paths src --build-base build --install-base install \
      --event-handlers console_direct- \
      --cmake-args -DPython3_EXECUTABLE="$venv/bin/python" -DBUILD_TESTING=OFF
  ) >>"$log" 2>&1 || { tail -20 "$log" >&2; die "colcon build of ros_ws failed (full log: $log)"; }
  echo "$build_hash" >"$root/ros_ws/install/.etoc-build"
  did+=("built etoc_msgs in ros_ws")
fi

if [ ${#did[@]} -eq 0 ]; then
  echo "setup.sh: up to date (.venv and ros_ws/install match requirements.txt and the .msg files)"
else
  summary=$(IFS=,; echo "${did[*]}")
  echo "setup.sh: ${summary//,/, }; source scripts/env.sh to use it"
fi
