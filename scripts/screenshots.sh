#!/usr/bin/env bash
# Screenshots of what a user sees in the rerun viewer: a smoke run of each environment, each
# recording opened in the real viewer on a virtual X screen, written as OUT/ENV.png.
# Needs Xvfb and a Vulkan driver (Debian: apt install xvfb mesa-vulkan-drivers); rerun's GL
# backend cannot draw to the R32Float textures the viewer uses, so it is Vulkan or nothing.
# Usage: scripts/screenshots.sh [OUT] [ENV...]    (default: docs/screenshots maze ant kuka)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
out="${1:-$here/docs/screenshots}"
shift || true
envs=("$@")
[ $# -eq 0 ] && envs=(maze ant kuka)
py="$here/.venv/bin"
command -v Xvfb >/dev/null || { echo "screenshots: Xvfb is missing (apt install xvfb mesa-vulkan-drivers)" >&2; exit 2; }
mkdir -p "$out"
work="$(mktemp -d)"
display=":$((90 + RANDOM % 9))"
Xvfb "$display" -screen 0 2400x1300x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill $xvfb 2>/dev/null; rm -rf "$work"' EXIT
sleep 1
for env in "${envs[@]}"; do
    "$py/taxons" start "$here/jobs/$env-smoke.toml" --store "$work/$env" --quiet --workers 1
    DISPLAY="$display" timeout 300 "$py/rerun" --renderer vulkan --window-size 2400x1300 \
        --screenshot-to "$out/$env.png" "$work/$env/run.rrd" >"$work/$env-viewer.log" 2>&1 \
        || { echo "screenshots: the viewer failed on $env:" >&2; tail -3 "$work/$env-viewer.log" >&2; exit 1; }
    # the viewer draws at twice the window's size; half of it reads as well, at a quarter the bytes
    "$py/python" -c "import sys; from PIL import Image; i = Image.open(sys.argv[1]); i.resize((i.width // 2, i.height // 2), Image.LANCZOS).save(sys.argv[1], optimize=True)" "$out/$env.png"
    echo "$out/$env.png"
done
