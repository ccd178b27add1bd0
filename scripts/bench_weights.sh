#!/usr/bin/env bash
# f16 weights against f32 ones, in one sitting on one release binary: `bayesdepth bench` on
# the full-width synthetic network (encoder 64-512, decoder 16-256) at 192x256, M = 1 and 8,
# alternating `--weights f32` and `--weights f16` (which rounds the synthetic f32 values to
# f16: the kernels then read f16 textures, or f16 pairs where they read storage buffers)
# ROUNDS times (default 3), on the system's lavapipe and on Mesa 25 (scripts/mesa25.sh).
# Extra environment passes through: BAYESDEPTH_CONV_READS=storage times the direct paths'
# storage reads (the browser's SwiftShader path) instead of lavapipe's textures. Prints each
# run's probe, times and weight memory, labelled. Run it on an idle machine.
#   bash scripts/bench_weights.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-3}"
cargo build --release --quiet -p bayesdepth-cli
bd=target/release/bayesdepth
mesa25="$(bash scripts/mesa25.sh | tail -n 1)"
echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), $(nproc) cores," \
  "avx512f: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no);" \
  "BAYESDEPTH_CONV_READS=${BAYESDEPTH_CONV_READS:-(unset)}; $(date -u +%FT%TZ); $(git rev-parse --short HEAD)"
for r in $(seq "$rounds"); do
  for mesa in system 25; do
    for weights in f32 f16; do
      icd=()
      if [ "$mesa" = 25 ]; then icd=(env VK_ICD_FILENAMES="$mesa25"); fi
      "${icd[@]}" "$bd" bench --synthetic paper --size 192x256 --passes 1,8 --runs 3 \
        --weights "$weights" 2>/dev/null \
        | grep -E '^(driver|convs|fma probe|M=|gpu memory)' | tr '\n' ' ' \
        | sed "s/^/round $r, mesa $mesa, --weights $weights: /"
      echo
    done
  done
done
