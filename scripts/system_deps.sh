#!/usr/bin/env bash
# System libraries the Python wheels need but do not ship:
#   libusb-1.0-0   open3d's wheels fail to import without libusb-1.0.so.0
#   libegl1, libegl-mesa0, libgl1   pybullet's EGL renderer on Mesa's llvmpipe (headless)
#   build-essential, python3-dev     evdev (lerobot -> pynput) is on PyPI as source only, and
#                                    torch.compile's C++ kernels need a compiler and Python.h
#   python3-venv                     Debian's Python makes no venv without it (ensurepip)
#   chromium, chromium-driver        the headless browser of the `vlink teleop` page's tests
#   libhidapi-hidraw0                 hidapi, which easyhid opens for a SpaceMouse (--device spacemouse)
#                                    (Selenium drives /usr/bin/chromedriver; nothing downloaded)
# As root this installs them with apt-get; otherwise it prints the one command to run.
set -euo pipefail
pkgs=(libusb-1.0-0 libegl1 libegl-mesa0 libgl1 build-essential python3-dev python3-venv
      chromium chromium-driver libhidapi-hidraw0)
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "vlink: system libraries missing (${missing[*]}); install their equivalents for your OS" >&2
  exit 1
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "vlink: system libraries missing; run:  sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi
echo "vlink: installing system libraries: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
