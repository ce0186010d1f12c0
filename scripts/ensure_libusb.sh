#!/usr/bin/env bash
# Open3D links against libusb-1.0; install it where it is missing (Debian/Ubuntu, as root), or say how.
set -euo pipefail
if ldconfig -p 2>/dev/null | grep -q 'libusb-1\.0\.so\.0'; then
  exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "[dfgat] libusb-1.0 is missing (Open3D needs it): installing the Debian package libusb-1.0-0"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  # --reinstall also restores the library when the package is registered but its files are gone
  apt-get install -y -qq --reinstall libusb-1.0-0 >/dev/null
  exit 0
fi
cat >&2 <<'MSG'
[dfgat] Open3D needs the system library libusb-1.0, which this machine lacks.
        Install it, then run make again:
          Debian/Ubuntu:  sudo apt-get install libusb-1.0-0
          Fedora/RHEL:    sudo dnf install libusb1
          conda:          conda install -c conda-forge libusb
MSG
exit 1
