#!/usr/bin/env bash
# Mutation check of the Winograd kernel tests: one wrong coefficient in one transform matrix
# (src/kernels/winograd.rs, where every transform's coefficients live once) must make the GPU
# test `winograd::winograd_convs_match_reference` fail, for the input (B^T), filter (G) and
# output (A^T) transform of each tile size. The host-only unit test that checks the matrices
# is left out, so that it is the kernels' tests that must catch each mutant.
# Each mutant is applied to the working tree, built and tested, and the file is restored on
# exit whatever happens. Prints one line per mutant; exits 1 if any mutant survives (or does
# not apply or build).
# Run: bash scripts/mutate_winograd.sh
set -euo pipefail
cd "$(dirname "$0")/.."
file=src/kernels/winograd.rs
backup="$(mktemp)"
cp "$file" "$backup"
trap 'cp "$backup" "$file"; rm -f "$backup"' EXIT

# name | the line as it is | the line mutated (one coefficient changed)
mutants=(
  "F2 B^T row 3|&[0.0, 1.0, 0.0, -1.0],|&[0.0, 1.0, 0.0, 1.0],"
  "F2 G row 1|&[0.5, 0.5, 0.5],|&[0.5, 0.25, 0.5],"
  "F2 A^T row 1|at: rows(&[&[1.0, 1.0, 1.0, 0.0], &[0.0, 1.0, -1.0, -1.0]]),|at: rows(\&[\&[1.0, 1.0, 1.0, 0.0], \&[0.0, 1.0, -1.0, -2.0]]),"
  "F4 B^T row 3|&[0.0, -2.0, -1.0, 2.0, 1.0, 0.0],|&[0.0, -1.0, -1.0, 2.0, 1.0, 0.0],"
  "F4 G row 3|&[1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],|&[1.0 / 12.0, 1.0 / 12.0, 1.0 / 6.0],"
  "F4 A^T row 3|&[0.0, 1.0, -1.0, 8.0, -8.0, 1.0],|&[0.0, 1.0, -1.0, 4.0, -8.0, 1.0],"
)
survived=0
for m in "${mutants[@]}"; do
  IFS='|' read -r name from to <<< "$m"
  cp "$backup" "$file"
  python3 - "$file" "$from" "$to" <<'EOF'
import sys
path, old, new = sys.argv[1], sys.argv[2], sys.argv[3].replace("\\&", "&")
text = open(path).read()
if text.count(old) != 1:
    sys.exit(f"mutant does not apply: {old!r} occurs {text.count(old)} times")
open(path, "w").write(text.replace(old, new))
EOF
  if ! cargo nextest run -p bayesdepth --no-run > /tmp/mutant_build.log 2>&1; then
    echo "mutant '$name': does not build (see /tmp/mutant_build.log)"
    survived=1
    continue
  fi
  if cargo nextest run -p bayesdepth -E 'test(=winograd::winograd_convs_match_reference)' > /tmp/mutant_test.log 2>&1; then
    echo "mutant '$name': SURVIVED (the kernel tests passed with it)"
    survived=1
  else
    why="$(grep -m1 -o 'max abs diff [^ ]* at [0-9]*' /tmp/mutant_test.log || true)"
    if [ -z "$why" ]; then
      echo "mutant '$name': the test failed without a tolerance failure (see /tmp/mutant_test.log)"
      survived=1
    else
      echo "mutant '$name': killed ($why)"
    fi
  fi
done
exit "$survived"
