#!/usr/bin/env bash
# Builds the Python package (python/, PyO3 + maturin) as a wheel and installs it into the
# weights_tools environment (or the python given as PYTHON).
#
#   bash scripts/python.sh            a wheel of the dev profile (what the tests use: it shares
#                                     the test build's compiled dependencies)
#   bash scripts/python.sh --release  an optimized wheel, the one to hand out
#
# Prints the wheel's path on its last line.
set -euo pipefail
cd "$(dirname "$0")/.."
python="${PYTHON:-$(bash weights_tools/setup_venv.sh | tail -n 1)}"
profile=dev
case "${1:-}" in
  --release) profile=release ;;
  "") ;;
  *) echo "usage: $0 [--release]" >&2; exit 2 ;;
esac
out="target/wheels/$profile"
rm -rf "$out"
"$(dirname "$python")/maturin" build --quiet -m python/Cargo.toml --profile "$profile" --strip \
  --interpreter "$python" --out "$out" >&2
wheel="$(ls "$out"/bayesdepth-*.whl)"
"$python" -m pip install -q --disable-pip-version-check --force-reinstall --no-deps "$wheel" >&2
echo "$wheel"
