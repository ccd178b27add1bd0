#!/usr/bin/env bash
# bayesdepth on its adapter vs the reference PyTorch model on the CPU, same widths and size,
# one run after the other on the same machine; prints both and the ratio.
#   bash scripts/bench_compare.sh [paper|demo] [HxW]
set -euo pipefail
cd "$(dirname "$0")/.."
widths="${1:-paper}"
size="${2:-192x256}"
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
cargo build --release --quiet
tmp="$(mktemp -d)"
./target/release/bayesdepth bench --synthetic "$widths" --size "$size" --passes 1 --runs 5 --json "$tmp/gpu.json"
"$python" weights_tools/bench_torch.py --widths "$widths" --size "$size" --runs 5 --json "$tmp/torch.json"
"$python" - "$tmp/gpu.json" "$tmp/torch.json" <<'PY'
import json, sys
g, t = (json.load(open(p)) for p in sys.argv[1:3])
r = g["pass"]["median_s"] / t["median_s"]
print(f"one pass: bayesdepth {g['pass']['median_s'] * 1e3:.1f} ms on {g['adapter']}, "
      f"{t['framework']} {t['median_s'] * 1e3:.1f} ms: ratio {r:.2f}x")
PY
rm -rf "$tmp"
