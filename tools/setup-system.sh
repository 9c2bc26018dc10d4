#!/usr/bin/env bash
# Installs the Debian packages given as arguments that are not installed yet.
# Run by `make setup`; needs root (or sudo) only when something is missing.
set -euo pipefail
missing=()
for pkg in "$@"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "setup: installing Debian packages: ${missing[*]}"
sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
export DEBIAN_FRONTEND=noninteractive
if ! $sudo apt-get install -y -q "${missing[@]}" >/tmp/ced-apt.log 2>&1; then
  $sudo apt-get update -q >>/tmp/ced-apt.log 2>&1
  $sudo apt-get install -y -q "${missing[@]}" >>/tmp/ced-apt.log 2>&1 || {
    echo "setup: apt-get install failed, see /tmp/ced-apt.log" >&2; tail -20 /tmp/ced-apt.log >&2; exit 1; }
fi
