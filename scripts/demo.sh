#!/usr/bin/env bash
# The main job on a fresh machine: system packages, a release build, and `bayesdepth predict`
# with the shipped demo model (MC dropout, 16 passes) on the example images. Outputs go to
# out/demo/: per image the 16-bit depth PNG, depth/epistemic/aleatoric/total .npy maps,
# colormapped depth and uncertainty PNGs, and a PLY point cloud.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system_deps.sh
cargo build --release --quiet
./target/release/bayesdepth info
./target/release/bayesdepth predict examples/images/*.png --passes 16 --ply --out out/demo --json out/demo/summary.json
