#!/usr/bin/env bash
# Batched MC samples in one sitting: `bayesdepth bench` on the full-width synthetic network at
# 192x256 for each batch B in BATCHES (default "1 2 4 8"), alternating ROUNDS times (default
# 3): CEnc at M = 1 and 8, CDec at M = 32. Prints the labelled medians; the ratios of the
# issue (CEnc M = 8 over one pass at B = 1, CDec M = 32 at B against 32 full passes) are
# computed from them in docs/performance.md. Run it on an otherwise idle machine.
#   bash scripts/bench_batch.sh [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-3}"
batches="${BATCHES:-1 2 4 8}"
cargo build --release --quiet
bd=target/release/bayesdepth
for r in $(seq "$rounds"); do
  for b in $batches; do
    "$bd" bench --synthetic paper --size 192x256 --passes 1,8 --runs 5 --batch "$b" 2>/dev/null \
      | grep -E '^M=' | sed "s/^/round $r, CEnc, B = $b: /"
    "$bd" bench --synthetic paper --variant CDec --size 192x256 --passes 32 --runs 3 --batch "$b" \
      2>/dev/null | grep -E '^M=32' | sed "s/^/round $r, CDec, B = $b: /"
  done
done
