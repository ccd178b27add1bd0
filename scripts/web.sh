#!/usr/bin/env bash
# Builds the browser package (web/, wasm32 + WebGPU) into web/pkg/ and serves web/ on
# 127.0.0.1 (Python's http.server; port 8080 unless given). Open the printed address in a
# browser with WebGPU.
#
#   bash scripts/web.sh [PORT]        build, then serve
#   bash scripts/web.sh --build-only  build only (scripts/test_web.sh)
#
# Installs what it lacks: the wasm32-unknown-unknown target (rustup) and wasm-bindgen-cli of
# the wasm-bindgen version in Cargo.lock (cargo install, a few minutes the first time).
set -euo pipefail
cd "$(dirname "$0")/.."
build_only=0
port=8080
case "${1:-}" in
  --build-only) build_only=1 ;;
  "") ;;
  *) port="$1" ;;
esac
if command -v rustup > /dev/null && ! rustup target list --installed | grep -qx wasm32-unknown-unknown; then
  rustup target add wasm32-unknown-unknown >&2
fi
want="$(awk '/^name = "wasm-bindgen"$/ { getline; gsub(/[^0-9.]/, ""); print; exit }' Cargo.lock)"
have="$(wasm-bindgen --version 2> /dev/null | awk '{ print $2 }' || true)"
if [ "$have" != "$want" ]; then
  echo "installing wasm-bindgen-cli $want (have: ${have:-none})" >&2
  # Unoptimized: it runs once per build on a 3 MB module (under a second either way), and
  # compiles in 93 s instead of 236 s on the 2-core development machine.
  CARGO_PROFILE_RELEASE_OPT_LEVEL=0 CARGO_PROFILE_RELEASE_DEBUG=false \
    cargo install --quiet wasm-bindgen-cli --version "$want" --bin wasm-bindgen >&2
fi
cargo build --quiet -p bayesdepth-web --lib --release --target wasm32-unknown-unknown
rm -rf web/pkg
wasm-bindgen --target web --no-typescript --out-dir web/pkg \
  target/wasm32-unknown-unknown/release/bayesdepth_web.wasm
mkdir -p web/pkg/examples
cp examples/images/*.png web/pkg/examples/
(cd web/pkg/examples && ls *.png | awk 'BEGIN { printf "[" } { printf "%s\"%s\"", (NR > 1 ? ", " : ""), $0 } END { print "]" }') \
  > web/pkg/examples.json
# The shipped ensemble, for the page's model choice (the demo model is built in).
mkdir -p web/pkg/models
cp models/ensemble.safetensors web/pkg/models/
echo "built web/pkg ($(du -k web/pkg/bayesdepth_web_bg.wasm | cut -f1) KiB of wasm)" >&2
if [ "$build_only" = 1 ]; then
  exit 0
fi
echo "serving web/ at http://127.0.0.1:$port/ (Ctrl-C stops)" >&2
exec python3 -m http.server "$port" --bind 127.0.0.1 --directory web
