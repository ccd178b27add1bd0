#!/usr/bin/env bash
# A/B in one sitting: builds revision BASE (default: the first parent of HEAD) in a worktree
# under $TMPDIR with a target directory of its own per revision (target/ab-build/REV: sharing
# target/ made cargo record the worktree's sources as the workspace's, so the work tree's own
# build then counted as fresh and kept the base binary; one ab-build shared by all revisions
# left release/bayesdepth holding the last revision built whenever cargo found an earlier
# one's artifacts fresh, so a second A/B against that earlier revision ran the wrong base),
# keeps its binary in target/ab/, then
# runs `bayesdepth bench` alternately with the base binary and the
# working tree's, ROUNDS times (default 2), on the full-width synthetic network at 192x256
# (M = 1 and 8) and on the demo model at 96x128 (M = 1 and 16). Prints the median lines of
# each run, labelled. Run it on an otherwise idle machine.
#   bash scripts/bench_ab.sh [BASE] [ROUNDS]
set -euo pipefail
cd "$(dirname "$0")/.."
base="${1:-HEAD~1}"
rounds="${2:-2}"
rev="$(git rev-parse --short "$base")"
tree="${TMPDIR:-/tmp}/bayesdepth-ab-$rev"
mkdir -p target/ab
if [ ! -d "$tree" ]; then
  git worktree add --detach -q "$tree" "$rev"
fi
top="$PWD"
(cd "$tree" && CARGO_TARGET_DIR="$top/target/ab-build/$rev" cargo build --release --quiet --bin bayesdepth)
old="target/ab/bayesdepth-$rev"
cp "target/ab-build/$rev/release/bayesdepth" "$old"
cargo build --release --quiet
new="target/release/bayesdepth"
if cmp -s "$old" "$new"; then
  echo "bench_ab: the base and work-tree binaries are identical; nothing to compare" >&2
  exit 1
fi
for r in $(seq "$rounds"); do
  for side in base new; do
    if [ "$side" = base ]; then bd="$old"; label="$rev"; else bd="$new"; label="work tree"; fi
    "$bd" bench --synthetic paper --size 192x256 --passes 1,8 --runs 5 2>/dev/null \
      | grep -E '^(M=|gpu memory)' | sed "s/^/round $r, $label, paper 192x256: /"
    "$bd" bench --passes 1,16 --runs 5 2>/dev/null \
      | grep -E '^(M=|gpu memory)' | sed "s/^/round $r, $label, demo 96x128: /"
  done
done
