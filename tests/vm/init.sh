#!/bin/busybox sh
# /init of the sbw vcan test VM; packed into the initramfs by tests/vm/initramfs.py.
#
# Loads virtio/9p/CAN modules, mounts the host's / (9p tag host0, read-only) as
# the new root, creates vcan0, mounts proc/sys/dev and a tmpfs on /run inside it, mounts the
# writable share (9p tag sbwshare) at the same absolute path as on the host
# (kernel argument sbw_share=PATH), then chroots and runs PATH/boot.sh, which
# the host writes (it execs the guest agent). When that returns: poweroff.
/bin/busybox mkdir -p /proc /sys /dev /newroot /usr/bin /usr/sbin /sbin
/bin/busybox --install -s
export PATH=/bin:/sbin:/usr/bin:/usr/sbin

log() { echo "sbw-init: $*"; }
fail() { echo "sbw-init: FAILED: $*"; sync; poweroff -f; }

mount -t proc proc /proc || fail "mount /proc"
mount -t sysfs sysfs /sys || fail "mount /sys"
mount -t devtmpfs devtmpfs /dev || fail "mount /dev"

while read -r mod; do
    insmod "/lib/modules/$mod" || fail "insmod $mod"
done < /modules.order

share=""
msize=262144
for arg in $(cat /proc/cmdline); do
    case "$arg" in
        sbw_share=*) share="${arg#sbw_share=}" ;;
        sbw_msize=*) msize="${arg#sbw_msize=}" ;;
    esac
done
[ -n "$share" ] || fail "no sbw_share=PATH on the kernel command line"

R=/newroot
mount -t 9p -o "trans=virtio,version=9p2000.L,ro,msize=$msize,cache=loose" host0 "$R" \
    || fail "mount host root (9p tag host0)"

ip link set lo up || fail "ip link set lo up"
ip link add dev vcan0 type vcan || fail "ip link add dev vcan0 type vcan"
ip link set up vcan0 || fail "ip link set up vcan0"

mount -t proc proc "$R/proc" || fail "mount $R/proc"
mount -t sysfs sysfs "$R/sys" || fail "mount $R/sys"
mount -t devtmpfs devtmpfs "$R/dev" || fail "mount $R/dev"
mkdir -p "$R/dev/shm" "$R/dev/pts"
mount -t tmpfs -o mode=1777 tmpfs "$R/dev/shm" || fail "mount $R/dev/shm"
mount -t devpts devpts "$R/dev/pts" || fail "mount $R/dev/pts"
# The host's /tmp stays visible (read-only): the checkout and its venv may live there (CI
# clones into a temporary folder).  The guest's scratch space is a tmpfs on /run instead.
[ -d "$R/run" ] || fail "$R/run missing: no mount point for the guest tmpfs"
mount -t tmpfs -o mode=755 tmpfs "$R/run" || fail "mount $R/run"
mkdir -p "$R/run/sbw-tmp" && chmod 1777 "$R/run/sbw-tmp" || fail "mkdir $R/run/sbw-tmp"
mkdir -p "$R$share" || fail "mkdir $share"
mount -t 9p -o "trans=virtio,version=9p2000.L,msize=$msize" sbwshare "$R$share" \
    || fail "mount writable share (9p tag sbwshare) at $share"
[ -f "$R$share/boot.sh" ] || fail "$share/boot.sh not found in the writable share"

log "chroot ready, starting $share/boot.sh"
chroot "$R" /bin/sh "$share/boot.sh"
log "boot.sh exited with status $?"
sync
poweroff -f
