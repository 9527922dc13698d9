#!/bin/sh
# Install the Debian packages the vcan VM test tier needs (tests/vm, tests/system).
#
# Idempotent: does nothing when every package is already installed; otherwise runs
# `apt-get update` once and installs only the missing ones. Must run as root
# (the project's test command calls it on a fresh machine before pytest).
#
# The kernel itself is NOT installed here: tests/vm/image.py fetches it with
# `apt-get download` into ~/.cache/sbw-vcan-vm/ on first use.
set -eu

PACKAGES="qemu-system-x86 busybox-static cpio kmod can-utils iproute2"

missing=""
for pkg in $PACKAGES; do
    status=$(dpkg-query -W -f='${db:Status-Status}' "$pkg" 2>/dev/null || true)
    if [ "$status" != "installed" ]; then
        missing="$missing $pkg"
    fi
done

if [ -z "$missing" ]; then
    echo "install-system-deps: all present ($PACKAGES)"
    exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
    echo "install-system-deps: missing Debian packages:$missing" >&2
    echo "install-system-deps: run this script as root to install them" >&2
    exit 1
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "install-system-deps: apt-get not found; install manually:$missing" >&2
    exit 1
fi

echo "install-system-deps: installing:$missing"
export DEBIAN_FRONTEND=noninteractive
apt-get update
# shellcheck disable=SC2086  # word splitting of the package list is intended
apt-get install -y --no-install-recommends $missing
echo "install-system-deps: done"
