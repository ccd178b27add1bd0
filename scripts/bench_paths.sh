#!/usr/bin/env bash
# The conv paths and lavapipe's SIMD widths side by side in one sitting, on one release
# binary: `bayesdepth bench` on the full-width synthetic network at 192x256 (M = 1 and 8), each
# path forced with BAYESDEPTH_CONV_PATH and each width with LP_NATIVE_VECTOR_WIDTH (256 is
# lavapipe's default), alternating ROUNDS times (default 2), then one cold start per width and
# path with Mesa's shader cache off. PATHS (default "subgroup per-lane tiled") and WIDTHS
# (default "256") pick them, and READS (default "default": the device's own) where the direct
# paths read their weights and input rows (BAYESDEPTH_CONV_READS: storage, texture). Prints the labelled
# median, FMA-probe and cold-start lines and the CPU's name (lavapipe at 512 bits runs
# natively only where the CPU has AVX-512). Run it on an otherwise idle machine.
#   PATHS="subgroup tiled" WIDTHS="256 512" bash scripts/bench_paths.sh [ROUNDS]
#   PATHS=subgroup READS="storage texture" bash scripts/bench_paths.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-2}"
paths="${PATHS:-subgroup per-lane tiled}"
widths="${WIDTHS:-256}"
reads="${READS:-default}"
cargo build --release --quiet
bd=target/release/bayesdepth
echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), $(nproc) cores," \
  "avx512f: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no)"
echo "mesa-vulkan-drivers: $(dpkg-query -W -f '${Version}' mesa-vulkan-drivers 2>/dev/null || echo 'not from Debian') (the system's)"
echo "driver: $("$bd" info 2>/dev/null | sed -n 's/^driver: *//p') (the one that runs, VK_ICD_FILENAMES included)"
bench() { # width path reads args...
  local width="$1" path="$2" read="$3"
  shift 3
  [ "$read" = default ] && read=""
  LP_NATIVE_VECTOR_WIDTH="$width" BAYESDEPTH_CONV_PATH="$path" BAYESDEPTH_CONV_READS="$read" \
    "$bd" bench --synthetic paper --size 192x256 "$@" 2>/dev/null
}
for r in $(seq "$rounds"); do
  for w in $widths; do
    for p in $paths; do
      for d in $reads; do
        bench "$w" "$p" "$d" --passes 1,8 --runs 3 | grep -E '^(M=|fma probe)' \
          | sed "s/^/round $r, $p, $w bits, reads $d: /"
      done
    done
  done
done
for w in $widths; do
  for p in $paths; do
    for d in $reads; do
      bench "$w" "$p" "$d" --passes 1 --runs 1 --no-shader-cache | grep -E '^cold start' \
        | sed "s/^/$p, $w bits, reads $d, shader cache off: /"
    done
  done
done
