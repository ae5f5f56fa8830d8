#!/bin/busybox sh
# PID 1 of the vcan VM (see run-in-vm.sh). Loads the CAN and 9p modules, mounts the host's /
# read-only, brings up vcan0 and runs the job chrooted into the host tree.
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in $(cat /modules.order); do
    insmod "/modules/$m.ko" 2>/dev/console || echo "init: insmod $m failed" > /dev/console
done
# virtio-serial ports register asynchronously after the module loads: wait for all three.
i=0
while [ "$(ls /sys/class/virtio-ports 2>/dev/null | wc -l)" -lt 3 ] && [ $i -lt 100 ]; do
    sleep 0.05; i=$((i + 1))
done
for p in /sys/class/virtio-ports/*; do
    [ -e "$p/name" ] && ln -sf "/dev/$(basename "$p")" "/dev/port-$(cat "$p/name")"
done
mkdir -p /host
mount -t 9p -o trans=virtio,version=9p2000.L,ro,msize=262144,cache=loose hostroot /host \
    || { echo "init: cannot mount the host's / over 9p" > /dev/console; reboot -f; }
mount -t devtmpfs dev /host/dev
mount -t proc proc /host/proc
mount -t sysfs sys /host/sys
# /tmp is a fresh tmpfs, but a checkout (or the VM cache) may live under the host's /tmp:
# bind those directories (read-only, from the 9p view) back into the new /tmp.
mkdir -p /hosttmp
mount -o bind /host/tmp /hosttmp
mount -t tmpfs tmp /host/tmp
keep=$(sed -n 's/.*vmkeep=\([^ ]*\).*/\1/p' /proc/cmdline)
bound=""
for d in $(echo "$keep" | tr ',' '\n' | awk '{ print length($0) " " $0 }' | sort -n | cut -d' ' -f2-); do
    case "$d" in /tmp/?*) ;; *) continue ;; esac
    skip=""
    for b in $bound; do case "$d/" in "$b"/*) skip=1 ;; esac; done
    [ -n "$skip" ] && continue
    rel=${d#/tmp/}
    mkdir -p "/host/tmp/$rel" && mount -o bind "/hosttmp/$rel" "/host/tmp/$rel" \
        || echo "init: cannot bind $d into the guest's /tmp" > /dev/console
    bound="$bound $d"
done
mount -t tmpfs run /host/run
mkdir -p /host/dev/shm 2>/dev/null
mount -t tmpfs shm /host/dev/shm
ip link set lo up
ip link add dev vcan0 type vcan && ip link set vcan0 up \
    || echo "init: cannot create vcan0" > /dev/console
job=$(sed -n 's/.*vmjob=\([^ ]*\).*/\1/p' /proc/cmdline)
for n in out err status; do
    [ -c "/dev/port-$n" ] || [ -c "$(readlink -f "/dev/port-$n")" ] || echo "init: output port $n missing" > /dev/console
done
chroot /host /bin/sh "$job" > /dev/port-out 2> /dev/port-err
echo $? > /dev/port-status
sync
reboot -f
