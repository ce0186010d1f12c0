#!/usr/bin/env bash
# The report's browser test renders report.html in headless Chromium: CI installs it (Debian package
# chromium, as root) so that test runs instead of skipping. Elsewhere it is optional: say how.
set -euo pipefail
for name in chromium chromium-browser google-chrome; do
  command -v "$name" >/dev/null 2>&1 && exit 0
done
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "[dfgat] installing headless Chromium (Debian package chromium) for the report's browser test"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends chromium >/dev/null
  exit 0
fi
echo "[dfgat] no Chromium: the report's browser test will skip (install chromium to run it)" >&2
