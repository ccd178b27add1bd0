#!/usr/bin/env bash
# The static checks CI runs before the tests: formatting, clippy with every warning an error
# (the whole workspace and its tests natively; the core without its test-only `internals`
# feature, so that code only the tests use shows up as dead; the core and the browser crate
# for wasm32), and the libraries' API docs with warnings denied.
set -euo pipefail
cd "$(dirname "$0")/.."
if command -v rustup > /dev/null && ! rustup target list --installed | grep -qx wasm32-unknown-unknown; then
  rustup target add wasm32-unknown-unknown >&2
fi
cargo fmt --all -- --check
cargo clippy --quiet --workspace --all-targets -- -D warnings
cargo clippy --quiet -p bayesdepth --lib -- -D warnings
cargo clippy --quiet -p bayesdepth -p bayesdepth-web --lib --target wasm32-unknown-unknown -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --quiet --workspace --no-deps --lib
echo "lint: fmt, clippy (native, core without internals, wasm32) and rustdoc clean"
