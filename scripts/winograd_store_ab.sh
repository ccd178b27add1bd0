#!/usr/bin/env bash
# What a Winograd conv's stores cost, build against build: builds the work tree as it is and
# with each patch of scripts/patches/winograd_*.patch applied (then taken off again), keeps the
# binaries in target/ab/, and runs scripts/winograd_stages.sh over them, ROUNDS times
# (default 3), then one pass (`bench --passes 1 --runs 5`) of each, alternating. The patches
# are experiments, not options:
# - one_store: the input transform computes all of its tiles' transformed values but stores
#   one vec4 of their sum instead of each (the GEMM then reads garbage: timings only);
# (A second patch, v_buffer, kept the transformed input in a storage buffer that the GEMM
# reads as one; since it measured faster on Mesa 25 that is the code itself there,
# DeviceProfile::winograd_input, and the patch is gone: its runs are in winograd_stores.txt.)
# The environment picks the Mesa (VK_ICD_FILENAMES) and the tile (BAYESDEPTH_WINOGRAD). The
# work tree's files the patches touch must be unmodified; the patches were made against
# 1c45718, and `git apply` refuses one (and the script stops) once the code it touches moves.
#   bash scripts/winograd_store_ab.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-3}"
mkdir -p target/ab
cargo build --release --quiet --bin bayesdepth
bins=(target/ab/winograd-store-base)
cp target/release/bayesdepth "${bins[0]}"
for patch in scripts/patches/winograd_*.patch; do
  name="$(basename "$patch" .patch)"
  git apply "$patch"
  trap 'git apply -R "$patch"' EXIT
  cargo build --release --quiet --bin bayesdepth
  git apply -R "$patch"
  trap - EXIT
  cp target/release/bayesdepth "target/ab/$name"
  bins+=("target/ab/$name")
done
# Leave target/release holding the work tree's build.
cargo build --release --quiet --bin bayesdepth
echo "cpu: $(lscpu | sed -n 's/^Model name: *//p'); $(date -u +%FT%TZ); $(git rev-parse --short HEAD)"
bash scripts/winograd_stages.sh "$rounds" "${bins[@]}"
for r in $(seq "$rounds"); do
  for bin in "${bins[@]}"; do
    "$bin" bench --synthetic paper --size 192x256 --passes 1 --runs 5 2>/dev/null \
      | grep -E '^(fma probe|M=1 )' | tr -s ' ' | cut -c1-60 | paste -sd' ' | sed "s|^|round $r $bin: |"
  done
done
