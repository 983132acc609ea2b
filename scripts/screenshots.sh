#!/usr/bin/env bash
# Screenshots of what a user sees in the rerun viewer (`taxons view STORE --screenshot`, a
# headless viewer at the store's last generation), written as OUT/NAME.png. Each argument is
# either an environment (maze, ant, kuka: its smoke job is run first, into a temporary store)
# or NAME=STORE, a store of your own (a finished full-budget run, say).
# Needs a Vulkan driver (Debian: apt install mesa-vulkan-drivers, the CPU's lavapipe); rerun's
# GL backend cannot draw to the R32Float textures the viewer uses, so it is Vulkan or nothing.
# Usage: scripts/screenshots.sh [OUT] [ENV | NAME=STORE ...]   (default: docs/screenshots maze ant kuka)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-$here/docs/screenshots}"
shift || true
targets=("$@")
[ $# -eq 0 ] && targets=(maze ant kuka)
py="$here/.venv/bin"
mkdir -p "$out"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
for target in "${targets[@]}"; do
    if [[ "$target" == *=* ]]; then
        name="${target%%=*}"
        store="${target#*=}"
    else
        name="$target"
        store="$work/$target"
        "$py/taxons" start "$here/jobs/$target-smoke.toml" --store "$store" --quiet --workers 1
    fi
    "$py/taxons" view "$store" --screenshot "$out/$name.png"
    # a 2400x1300 window in full reads as well at half the size, at a quarter the bytes
    "$py/python" -c "import sys; from PIL import Image; i = Image.open(sys.argv[1]); i.resize((i.width // 2, i.height // 2), Image.LANCZOS).save(sys.argv[1], optimize=True)" "$out/$name.png"
done
