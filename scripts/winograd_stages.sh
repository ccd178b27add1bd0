#!/usr/bin/env bash
# Winograd stages, build against build: runs `bench --profile` (one batch of 4 at 192x256 on
# the full-width synthetic network) with each binary in turn, ROUNDS times, and prints per run
# the FMA probe, the profile's total and each stage (input transform, GEMM, output
# transform) summed over the Winograd convs. The environment picks the tile and the Mesa
# (BAYESDEPTH_WINOGRAD, VK_ICD_FILENAMES). Against the stages a change leaves alone, the one
# it changes stays readable on a noisy host.
#   bash scripts/winograd_stages.sh ROUNDS BIN [BIN ...]
set -euo pipefail
rounds="$1"
shift
for r in $(seq "$rounds"); do
  for bin in "$@"; do
    "$bin" bench --synthetic paper --size 192x256 --passes 1 --runs 2 --profile 2>/dev/null | awk -v bin="$bin" -v r="$r" '
      /ms in the kernels/ { match($0, /total [0-9.]+/); total = substr($0, RSTART + 6, RLENGTH - 6) }
      /^  input transform/ { input += $3 }
      /^  gemm/ { gemm += $2 }
      /^  output transform/ { output += $3 }
      /^fma probe/ { fma = $3 }
      END { printf "round %s %s: fma %s total %s  input %.1f gemm %.1f output %.1f\n", r, bin, fma, total, input, gemm, output }'
  done
done
