#!/usr/bin/env bash
# The main job on a fresh machine: system packages, a release build, and `bayesdepth info`
# (the adapter it will run on).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/system_deps.sh
cargo run --release --quiet -- info
