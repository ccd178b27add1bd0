#!/usr/bin/env bash
# bayesdepth on its adapter vs the reference PyTorch model on the CPU, same widths and size,
# one run after the other on the same machine; prints both and the ratio, for one pass and for
# M = 8 CEnc samples (bayesdepth with its automatic batch, PyTorch as one batch of 8).
#   bash scripts/bench_compare.sh [paper|demo] [HxW]
set -euo pipefail
cd "$(dirname "$0")/.."
widths="${1:-paper}"
size="${2:-192x256}"
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
cargo build --release --quiet
tmp="$(mktemp -d)"
./target/release/bayesdepth bench --synthetic "$widths" --size "$size" --passes 1,8 --runs 5 --json "$tmp/gpu.json"
"$python" weights_tools/bench_torch.py --widths "$widths" --size "$size" --runs 5 --json "$tmp/torch.json"
"$python" weights_tools/bench_torch.py --widths "$widths" --size "$size" --runs 5 --batch 8 --json "$tmp/torch8.json"
"$python" - "$tmp/gpu.json" "$tmp/torch.json" "$tmp/torch8.json" <<'PY'
import json, sys
g, t, t8 = (json.load(open(p)) for p in sys.argv[1:4])
r = g["pass"]["median_s"] / t["median_s"]
print(f"one pass: bayesdepth {g['pass']['median_s'] * 1e3:.1f} ms on {g['adapter']}, "
      f"{t['framework']} {t['median_s'] * 1e3:.1f} ms: ratio {r:.2f}x")
m8 = next(p for p in g["predictions"] if p["passes"] == 8)
r8 = m8["median_s"] / t8["median_s"]
print(f"M = 8 (CEnc): bayesdepth {m8['median_s'] * 1e3:.1f} ms at batch {g['batch']}, "
      f"{t8['framework']} {t8['median_s'] * 1e3:.1f} ms as one batch of 8: ratio {r8:.2f}x")
PY
rm -rf "$tmp"
