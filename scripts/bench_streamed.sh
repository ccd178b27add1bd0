#!/usr/bin/env bash
# A deep ensemble resident against streamed through weight slots (`--resident K`), in one
# sitting on one release binary: `bayesdepth bench` on a 5-member ensemble of synthetic
# full-width members (encoder 64-512, decoder 16-256) at 192x256, one pass a member, one
# member per dispatch, alternating resident, K = 1 and K = 2 slots ROUNDS times (default 2).
# Prints each run's time per image and GPU memory, labelled. MESA=25 runs it on Mesa 25
# (scripts/mesa25.sh) instead of the system's lavapipe. Run it on an idle machine.
#   bash scripts/bench_streamed.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-2}"
cargo build --release --quiet
bd=target/release/bayesdepth
if [ "${MESA:-system}" = 25 ]; then
  export VK_ICD_FILENAMES="$(bash scripts/mesa25.sh | tail -n 1)"
fi
echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), $(nproc) cores," \
  "avx512f: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no)"
echo "driver: $("$bd" info 2>/dev/null | sed -n 's/^driver: *//p')"
for r in $(seq "$rounds"); do
  for resident in all 1 2; do
    extra=()
    if [ "$resident" != all ]; then extra=(--resident "$resident"); fi
    "$bd" bench --synthetic paper --variant none --members 5 --batch 1 --size 192x256 \
      --passes 1 --runs 3 "${extra[@]}" 2>/dev/null \
      | grep -E '^(pass \(M=1\)|gpu memory)' | sed "s/^/round $r, resident $resident: /"
  done
done
