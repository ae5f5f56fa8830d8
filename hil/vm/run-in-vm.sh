#!/usr/bin/env bash
# Runs a command inside a small VM whose kernel has CAN (vcan0 is up), with the host's
# files visible, and exits with the command's exit status.
#
#   hil/vm/run-in-vm.sh [--] COMMAND [ARGS...]
#
# The host's / is shared read-only over 9p and the command runs chrooted into it, in the
# current directory, so cargo-built binaries run unchanged. /tmp, /run and /dev/shm are
# fresh tmpfs inside (the checkout, the cache and the current directory stay visible there
# when they live under /tmp). Output comes back through virtio-serial ports into files (a stdio
# chardev without stdin would block the guest), printed when the VM has stopped.
#
# First use downloads Debian's linux-image-6.1.0-*-amd64 (not -cloud: it lacks CAN and 9p)
# and busybox-static with `apt-get download` and unpacks them with `dpkg-deb -x` into the
# cache (default target/vm); nothing is installed. Needs qemu-system-x86 and python3.
# KVM here is a nested PVM that cannot boot a stock kernel, so QEMU uses TCG.
#
# Environment: EXC_VM_CACHE (cache dir), EXC_VM_TIMEOUT_S (default 900), EXC_VM_MEM_MB
# (default 2048), EXC_VM_ENV (space-separated names of variables to pass in).
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
repo=$(cd "$here/../.." && pwd)
cache=${EXC_VM_CACHE:-$repo/target/vm}
timeout_s=${EXC_VM_TIMEOUT_S:-900}
mem=${EXC_VM_MEM_MB:-2048}

die() { echo "run-in-vm: $*" >&2; exit 125; }

[ "${1:-}" = "--" ] && shift
[ $# -ge 1 ] || die "usage: run-in-vm.sh [--] COMMAND [ARGS...]"
command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 not found: apt-get install qemu-system-x86"
command -v python3 >/dev/null || die "python3 not found"

prepare() {
    if [ ! -f "$cache/kernel.done" ]; then
        echo "run-in-vm: downloading the VM kernel and busybox into $cache (once)" >&2
        rm -rf "$cache/deb" "$cache/kernel" "$cache/busybox"
        mkdir -p "$cache/deb"
        local pkg
        pkg=$(apt-cache pkgnames linux-image-6.1.0- 2>/dev/null | grep -E '^linux-image-6\.1\.0-[0-9]+-amd64$' | sort -V | tail -n 1 || true)
        [ -n "$pkg" ] || die "no linux-image-6.1.0-*-amd64 in the apt lists: run apt-get update"
        (cd "$cache/deb" && apt-get -o APT::Sandbox::User=root download "$pkg" busybox-static >/dev/null) \
            || die "apt-get download $pkg busybox-static failed"
        dpkg-deb -x "$cache"/deb/linux-image-*.deb "$cache/kernel"
        dpkg-deb -x "$cache"/deb/busybox-static_*.deb "$cache/busybox"
        rm -rf "$cache/deb"
        echo "$pkg" > "$cache/kernel.done"
    fi
    # Rebuild the boot files whenever init.sh or mkvm.py change.
    local stamp
    stamp=$(cat "$here/init.sh" "$here/mkvm.py" | sha256sum | cut -c1-16)
    if [ "$(cat "$cache/boot.stamp" 2>/dev/null)" != "$stamp" ]; then
        python3 "$here/mkvm.py" --kernel-root "$cache/kernel" --busybox "$cache/busybox/bin/busybox" \
            --init "$here/init.sh" --out "$cache"
        echo "$stamp" > "$cache/boot.stamp"
    fi
}
prepare

run=$(mktemp -d "${TMPDIR:-/tmp}/exc-vm.XXXXXX")
trap 'rm -rf "$run"' EXIT
jobs_dir="$cache/jobs"
mkdir -p "$jobs_dir"
job="$jobs_dir/job.$$.$RANDOM.sh"
trap 'rm -rf "$run" "$job"' EXIT
{
    echo "cd $(printf '%q' "$PWD")"
    echo "export PATH=$(printf '%q' "$PATH") HOME=$(printf '%q' "${HOME:-/root}") EXC_VM_GUEST=1"
    echo "export RUST_BACKTRACE=${RUST_BACKTRACE:-1} RUST_LOG=$(printf '%q' "${RUST_LOG:-info}")"
    for v in ${EXC_VM_ENV:-}; do
        [ -n "${!v+x}" ] && echo "export $v=$(printf '%q' "${!v}")"
    done
    printf 'exec'
    printf ' %q' "$@"
    echo
} > "$job"
: > "$run/out"; : > "$run/err"; : > "$run/status"

timeout --foreground -k 10 "$timeout_s" qemu-system-x86_64 \
    -accel tcg,thread=multi -cpu max -smp 2 -m "$mem" \
    -kernel "$cache/vmlinux" -initrd "$cache/initramfs.cpio" \
    -append "console=ttyS0 $([ -n "${EXC_VM_DEBUG:-}" ] && echo debug || echo quiet) panic=-1 rdinit=/init vmjob=$job vmkeep=$repo,$cache,$PWD" \
    -display none -monitor none -serial "file:$run/console" -no-reboot -nic none \
    -virtfs "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap" \
    -device virtio-serial-pci \
    -chardev "file,id=out,path=$run/out" -device virtserialport,chardev=out,name=out \
    -chardev "file,id=err,path=$run/err" -device virtserialport,chardev=err,name=err \
    -chardev "file,id=st,path=$run/status" -device virtserialport,chardev=st,name=status \
    || echo "run-in-vm: qemu exited with status $? (timeout ${timeout_s}s?)" >&2

cat "$run/out"
cat "$run/err" >&2
status=$(tr -dc '0-9' < "$run/status")
if [ -z "$status" ]; then
    echo "run-in-vm: the command did not report an exit status; VM console:" >&2
    tail -n "${EXC_VM_CONSOLE_LINES:-40}" "$run/console" >&2 || true
    exit 125
fi
exit "$status"
