#!/usr/bin/env bash
# The project's test command (README): installs what the tests need, then runs format,
# lint, the no_std build check and every test, including the SocketCAN tests in the vcan VM.
# Works on a fresh Debian/Ubuntu machine with a Rust toolchain; run as root or with sudo.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s\n' "$*"; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

step "system packages (qemu-system-x86 for the vcan VM, can-utils as the independent CAN client)"
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
command -v candump >/dev/null || need+=(can-utils)
command -v python3 >/dev/null || need+=(python3)
command -v npm >/dev/null || need+=(npm)
command -v systemd-analyze >/dev/null || need+=(systemd)
python3 -c 'import venv, ensurepip' 2>/dev/null || need+=(python3-venv)
# apt lists are needed anyway: the VM runner downloads its kernel with apt-get download.
as_root apt-get update -qq
if [ ${#need[@]} -gt 0 ]; then
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}"
fi

step "python packages for the DBC cross-check (cantools, crc), the ONNX check (onnx, onnxruntime), the MCAP reader (mcap, jsonschema) and the Foxglove WebSocket client (websockets) in target/pyenv"
if [ ! -x target/pyenv/bin/python ]; then
    mkdir -p target
    python3 -m venv target/pyenv
fi
target/pyenv/bin/python -m pip install --quiet --disable-pip-version-check cantools==45.1.0 crc==8.0.0 \
    onnx==1.23.2 onnxruntime==1.32.0 numpy==2.4.6 mcap==1.6.0 jsonschema==4.26.0 websockets==15.0.1
export PYTHON="$PWD/target/pyenv/bin/python"

step "Foxglove's JSON Schemas (npm @foxglove/schemas 2.1.0), which the MCAP reader checks the recorder's Foxglove channels against, in target/foxglove-schemas.json"
if [ ! -s target/foxglove-schemas.json ]; then
    fg="$(mktemp -d)"
    (cd "$fg" && npm pack --silent @foxglove/schemas@2.1.0 >/dev/null && tar xzf foxglove-schemas-2.1.0.tgz)
    node -e 'process.stdout.write(JSON.stringify(require(process.argv[1])))' "$fg/package/jsonschema.js" \
        > target/foxglove-schemas.json
    rm -rf "$fg"
fi
export FOXGLOVE_SCHEMAS="$PWD/target/foxglove-schemas.json"

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy -D warnings"
cargo clippy --workspace --all-targets -- -D warnings

step "safety-core and machine-model libraries: no_std, no alloc"
if rustup target add thumbv7em-none-eabihf >/dev/null 2>&1; then
    cargo build -p safety-core --lib --no-default-features --target thumbv7em-none-eabihf
    cargo build -p ipc-schema --lib --no-default-features --target thumbv7em-none-eabihf
    cargo build -p machine-model --lib --no-default-features --target thumbv7em-none-eabihf
else
    echo "rustup could not add thumbv7em-none-eabihf here; checking the no_std build on the host instead"
    cargo build -p safety-core --lib --no-default-features
fi

step "cargo test --workspace (cross-process, launcher, cantools and vcan-VM tests included)"
# Free space where target/ lives, before the test build (it adds about 2 GB to target/): a full
# disk shows up later as a linker error, so the log says it here first.
df -h . | sed -n 2p | awk '{print "disk: " $4 " free of " $2 " on " $6}'
cargo test --workspace
