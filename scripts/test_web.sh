#!/usr/bin/env bash
# The browser build end to end: builds web/pkg (scripts/web.sh), drives web/index.html in
# headless Chromium (WebGPU on SwiftShader) through puppeteer-core, runs the demo model on an
# example image with M = 4 and seed 7, and compares the page's four planes with the native
# CLI's npy files for the same image, passes and seed (within 1e-4 of each plane's range).
# Prints one closing line; exits non-zero on any failure, no WebGPU adapter included.
#
#   bash scripts/test_web.sh [--screenshot]   --screenshot also saves docs/web.png
set -euo pipefail
cd "$(dirname "$0")/.."
shot=()
case "${1:-}" in
  --screenshot) shot=(--screenshot docs/web.png) ;;
  "") ;;
  *) echo "usage: $0 [--screenshot]" >&2; exit 2 ;;
esac
bash scripts/system_deps.sh web
bash scripts/web.sh --build-only
(cd web/test && npm ci --silent --no-audit --no-fund)
# The native side: the CLI named by BAYESDEPTH_CLI (scripts/test.sh passes the one its tests
# built), else a fresh build.
cli="${BAYESDEPTH_CLI:-}"
if [ -z "$cli" ]; then
  cargo build --quiet -p bayesdepth-cli
  cli=target/debug/bayesdepth
fi
image=room_000003.png passes=4 seed=7
native=target/web-test/native
rm -rf "$native"
"$cli" predict "examples/images/$image" --passes $passes --seed $seed --out "$native" > /dev/null 2>&1
node web/test/test_web.mjs --native "$native" --image "$image" --passes $passes --seed $seed "${shot[@]}"
