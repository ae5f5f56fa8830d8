#!/usr/bin/env python3
"""Builds the vcan VM's boot files from unpacked Debian packages.

- vmlinux: the XZ payload of vmlinuz decompressed to the ELF kernel (QEMU boots it through
  PVH, ~4 s instead of ~7 s for the bzImage under TCG).
- initramfs.cpio: busybox, the CAN and 9p modules in load order, and init.sh as /init
  (newc format, written here so that no cpio tool is needed).
"""
import argparse
import lzma
import os
import pathlib
import stat
import sys

MODULES = [
    # CAN
    "can-dev", "vcan", "can", "can-raw",
    # 9p over virtio-pci
    "virtio_ring", "virtio", "virtio_pci_legacy_dev", "virtio_pci_modern_dev", "virtio_pci",
    "netfs", "fscache", "9pnet", "9pnet_virtio", "9p",
    # virtio-serial (output ports)
    "virtio_console",
]


def extract_vmlinux(vmlinuz: pathlib.Path) -> bytes:
    data = vmlinuz.read_bytes()
    magic = b"\xfd7zXZ\x00"
    pos = data.find(magic)
    while pos >= 0:
        try:
            d = lzma.LZMADecompressor(format=lzma.FORMAT_XZ)
            out = d.decompress(data[pos:])
            if out.startswith(b"\x7fELF"):
                return out
        except lzma.LZMAError:
            pass
        pos = data.find(magic, pos + 1)
    sys.exit(f"mkvm: no XZ-compressed ELF kernel found in {vmlinuz}")


class Cpio:
    def __init__(self):
        self.buf = bytearray()
        self.ino = 1

    def _entry(self, name: str, mode: int, body: bytes = b""):
        name_b = name.encode() + b"\0"
        hdr = "070701" + "".join(
            f"{v:08x}"
            for v in (self.ino, mode, 0, 0, 1, 0, len(body), 0, 0, 0, 0, len(name_b), 0)
        )
        self.ino += 1
        self.buf += hdr.encode() + name_b
        self.buf += b"\0" * (-len(self.buf) % 4)
        self.buf += body
        self.buf += b"\0" * (-len(self.buf) % 4)

    def dir(self, name):
        self._entry(name, stat.S_IFDIR | 0o755)

    def file(self, name, body, mode=0o644):
        self._entry(name, stat.S_IFREG | mode, body)

    def finish(self) -> bytes:
        self._entry("TRAILER!!!", 0)
        return bytes(self.buf)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--kernel-root", required=True, type=pathlib.Path)
    ap.add_argument("--busybox", required=True, type=pathlib.Path)
    ap.add_argument("--init", required=True, type=pathlib.Path)
    ap.add_argument("--out", required=True, type=pathlib.Path)
    a = ap.parse_args()

    vmlinuz = sorted((a.kernel_root / "boot").glob("vmlinuz-*"))
    if not vmlinuz:
        sys.exit(f"mkvm: no boot/vmlinuz-* under {a.kernel_root}")
    (a.out / "vmlinux").write_bytes(extract_vmlinux(vmlinuz[-1]))

    found = {}
    for root in ("lib/modules", "usr/lib/modules"):
        for p in (a.kernel_root / root).rglob("*.ko*"):
            base = p.name.split(".ko")[0]
            found[base.replace("_", "-")] = p
    cpio = Cpio()
    for d in ("bin", "dev", "proc", "sys", "host", "modules", "tmp"):
        cpio.dir(d)
    cpio.file("bin/busybox", a.busybox.read_bytes(), 0o755)
    cpio.file("init", a.init.read_bytes(), 0o755)
    order = []
    for m in MODULES:
        p = found.get(m.replace("_", "-"))
        if p is None:
            print(f"mkvm: module {m} not found (built into this kernel?); skipping", file=sys.stderr)
            continue
        body = p.read_bytes()
        if p.name.endswith(".xz"):
            body = lzma.decompress(body)
        elif p.name.endswith(".zst"):
            sys.exit(f"mkvm: {p.name} is zstd-compressed; unsupported")
        cpio.file(f"modules/{m}.ko", body)
        order.append(m)
    cpio.file("modules.order", ("\n".join(order) + "\n").encode())
    (a.out / "initramfs.cpio").write_bytes(cpio.finish())
    print(f"mkvm: vmlinux and initramfs ({len(order)} modules) in {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
