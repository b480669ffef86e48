#!/usr/bin/env bash
# Install the system libraries open3d (and the netns system tests) need, and openssl (mua-nbv certs),
# when missing.
# As root: apt-get installs them. Otherwise: one line saying what to install, exit 1.
set -euo pipefail
need_libs=(libusb-1.0.so.0 libGL.so.1 libEGL.so.1 libX11.so.6 libudev.so.1)
pkgs="libusb-1.0-0 libgl1 libegl1 libx11-6 libudev1 iproute2 openssl"
missing=()
for lib in "${need_libs[@]}"; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || missing+=("$lib")
done
command -v ip >/dev/null 2>&1 || missing+=("ip")
command -v openssl >/dev/null 2>&1 || missing+=("openssl")
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "setup: installing system packages: $pkgs (missing: ${missing[*]})"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  # shellcheck disable=SC2086
  apt-get install -y -qq --no-install-recommends $pkgs >/dev/null
else
  echo "setup: missing ${missing[*]}; install the Debian packages: sudo apt-get install $pkgs" >&2
  exit 1
fi
