#!/usr/bin/env bash
# Screenshots of what a user sees in the rerun viewer (`taxons view STORE --screenshot`, a
# headless viewer at the store's last generation), written as OUT/NAME.png. Each argument is
# either an environment (maze, ant, kuka: its smoke job is run first, into a temporary store)
# or NAME=STORE, a store of your own (a finished full-budget run, say).
# Needs a Vulkan driver (Debian: apt install mesa-vulkan-drivers, the CPU's lavapipe); rerun's
# GL backend cannot draw to the R32Float textures the viewer uses, so it is Vulkan or nothing.
# Each picture's caption is read from its store (job, method, seed, generation, coverage, what it
# ran on) into OUT/README.md, one line a picture, so that no caption is typed in by hand.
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
    "$py/python" - "$store" "$out" "$name" <<'PY'
import json, subprocess, sys
from pathlib import Path

store, out, name = sys.argv[1:]
status = json.loads(subprocess.run(
    [str(Path(sys.executable).with_name("taxons")), "status", store, "--json"],
    check=True, capture_output=True, text=True,
).stdout)
ran = status["provenance"][0]
line = (
    f"- `{name}.png`: {status['method']} on {status['environment']}, seed {status['seed']}, "
    f"generation {status['generation']} of {status['generations']} ({status['state']}), "
    f"archive {status['archive_size']}, coverage {status['coverage']:.2f} %; "
    f"{ran['torch_threads']} torch thread(s) on {ran['cpu']} ({ran['torch_cpu_capability']} kernels), "
    f"taxons {ran['taxons']}"
)
readme = Path(out) / "README.md"
head = (
    "# Screenshots\n\n`taxons view STORE --screenshot` of each store, by "
    "`scripts/screenshots.sh`; each caption is read from its store.\n\n"
)
lines = [l for l in (readme.read_text().splitlines() if readme.exists() else [])
         if l.startswith("- `") and not l.startswith(f"- `{name}.png`")]
readme.write_text(head + "\n".join(sorted(lines + [line])) + "\n")
PY
done
