#!/usr/bin/env bash
# The pixels a lane of the direct conv paths computes (BAYESDEPTH_CONV_PIXELS: 16, 32, 64),
# side by side on both lavapipes in one sitting, on one release binary: `bayesdepth bench` on
# the full-width synthetic network at 192x256 (M = 1 and 8), alternating ROUNDS times (default
# 2), then one cold start per Mesa and pixel count with Mesa's shader cache off, its first
# pass profiled (`--profile-first`: on lavapipe each kernel's time then includes the compile
# of the pipeline it is the first to dispatch). The system's Mesa runs as it is, Mesa 25 from
# scripts/mesa25.sh (beside it, through VK_ICD_FILENAMES). PIXELS (default "64 32 16") and
# MESAS (default "system 25") pick them. Prints labelled lines; the cold profiles go to
# OUT (default target/bench_pixels/), one file per Mesa and count. Run it on an idle machine.
#   bash scripts/bench_pixels.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-2}"
pixels="${PIXELS:-64 32 16}"
mesas="${MESAS:-system 25}"
out="${OUT:-target/bench_pixels}"
mkdir -p "$out"
cargo build --release --quiet
bd=target/release/bayesdepth
icd25=""
case " $mesas " in *" 25 "*) icd25="$(bash scripts/mesa25.sh | tail -n 1)" ;; esac
echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), $(nproc) cores," \
  "avx512f: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no)"
run() { # mesa pixels args...
  local mesa="$1" px="$2"
  shift 2
  if [ "$mesa" = 25 ]; then
    VK_ICD_FILENAMES="$icd25" BAYESDEPTH_CONV_PIXELS="$px" "$bd" "$@" 2>/dev/null
  else
    BAYESDEPTH_CONV_PIXELS="$px" "$bd" "$@" 2>/dev/null
  fi
}
for m in $mesas; do
  echo "mesa $m: $(run "$m" 64 info | sed -n 's/^driver: *//p')"
done
for r in $(seq "$rounds"); do
  for m in $mesas; do
    for p in $pixels; do
      run "$m" "$p" bench --synthetic paper --size 192x256 --passes 1,8 --runs 3 \
        | grep -E '^(M=|fma probe)' | sed "s/^/round $r, mesa $m, $p pixels: /"
    done
  done
done
for m in $mesas; do
  for p in $pixels; do
    file="$out/cold_mesa${m}_${p}px.txt"
    run "$m" "$p" bench --synthetic paper --size 192x256 --passes 1 --runs 1 \
      --no-shader-cache --profile-first > "$file"
    grep -E '^cold start' "$file" | sed "s/^/mesa $m, $p pixels, shader cache off: /"
  done
done
