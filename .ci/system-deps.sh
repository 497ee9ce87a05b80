#!/usr/bin/env bash
# Install the Debian packages that the bpy module links against (and Mesa for Workbench/EEVEE),
# but only those that are missing, so a machine that has them needs neither root nor network.
set -euo pipefail
command -v dpkg-query >/dev/null 2>&1 || exit 0   # not Debian/Ubuntu: nothing we can do here
packages=(libgl1 libglx0 libglvnd0 libegl1 libegl-mesa0 libgl1-mesa-dri libx11-6 libxext6 libxi6
          libxfixes3 libxrender1 libxkbcommon0 libsm6 libice6 libxcb1 libxxf86vm1 libgomp1 libxau6
          libxdmcp6 libbsd0 libuuid1 python3.11-venv)
# `system-deps.sh bench`: also what the benchmark peers link against (open3d-cpu needs libusb).
if [ "${1:-}" = bench ]; then
  packages+=(libusb-1.0-0)
fi
missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
# python3.11-venv only matters when python3.11 cannot already make a venv (pyenv builds can).
if python3.11 -c "import ensurepip, venv" >/dev/null 2>&1; then
  missing=("${missing[@]/python3.11-venv}")
fi
missing=(${missing[@]+"${missing[@]}"})
[ ${#missing[@]} -eq 0 ] && exit 0
echo "system-deps: installing ${missing[*]}"
sudo_cmd=""
[ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
$sudo_cmd apt-get update -q
DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -q --no-install-recommends "${missing[@]}"
