#!/usr/bin/env bash
# The whole test suite: the static checks (scripts/lint.sh: fmt, clippy, rustdoc), system
# packages, the Python environment of weights_tools, the generated full-width fixtures, every
# Rust test (cargo nextest), the weights_tools pytest
# suite (Open3D reads the CLI's point clouds), the GPU tests again at lavapipe's second SIMD
# width, on Mesa 25 beside the system's 22.3, on the tiled GPU path, with Winograd convs forced on and off
# (and a mutation check of their tests), the Python package's
# tests (its Ray module on a local cluster), then the browser build's (scripts/test_web.sh).
# GPU tests run on lavapipe where there is no GPU. With BAYESDEPTH_REQUIRE_GPU=1 (as in CI) a
# GPU test fails when no adapter is found instead of announcing that it skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
# Each step's wall time on stderr, so that a CI log says where its minutes went.
step_start=$SECONDS
mark() {
  echo "test.sh: $1 took $((SECONDS - step_start)) s (${SECONDS} s in all)" >&2
  step_start=$SECONDS
}
bash scripts/lint.sh
mark "lint"
# Debian packages, Chromium and Node.js for the browser test included.
bash scripts/system_deps.sh web
mark "system packages"
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
mark "Python environment"
export BAYESDEPTH_PYTHON="$python"
# The full-width fixture (57 MB, not committed); its Rust test fails if it is missing.
"$python" weights_tools/make_fixtures.py --full --out tests/fixtures/full
mark "full fixtures"
export BAYESDEPTH_REQUIRE_FULL_FIXTURE=1
cargo nextest run --no-fail-fast
mark "workspace tests"
# The CLI that the CLI tests built serves the Python-side tests below (building it again with
# another feature set would compile three crates twice).
export BAYESDEPTH_CLI="$PWD/target/debug/bayesdepth"
# weights_tools' pytest suite (Open3D reads the CLI's point clouds there).
if [ -d weights_tools/tests ]; then
  "$python" -m pytest -q weights_tools/tests
fi
mark "weights_tools tests"
# The conv kernels, the PyTorch fixture and the predictor on a second SIMD geometry: lavapipe
# at 512 bits has subgroups of 16, so the convs run on workgroups of 16 lanes there (a GPU
# driver ignores the variable).
LP_NATIVE_VECTOR_WIDTH=512 cargo nextest run -p bayesdepth --no-fail-fast \
  -E 'test(/kernels::/) | test(/network::tiny/) | test(/bayes::/)'
mark "512-bit lavapipe"
# The second lavapipe: Mesa 25 (Debian's bookworm-backports 25.0.7, closer to what current
# CI images and distributions run; it compiles and runs the same kernels very differently),
# extracted beside the system's 22.3 by scripts/mesa25.sh and chosen with VK_ICD_FILENAMES:
# the conv kernels, the network (the PyTorch fixtures, tiny and full width, and its memory)
# and the predictor again on its own profile (the tiled path's reruns are the next step's).
BAYESDEPTH_EXPECT_MESA=25 VK_ICD_FILENAMES="$(bash scripts/mesa25.sh | tail -n 1)" \
  cargo nextest run -p bayesdepth --no-fail-fast \
  -E '(test(/kernels::/) | test(/network::/) | test(/bayes::/)) - test(/tiled/)'
mark "Mesa 25"
# The GPU path: discrete and integrated GPUs get the tiled conv kernel by default, which no GPU
# runs here, so the tests that run the network run again with it forced on lavapipe, with the
# 8x8 register tile of discrete GPUs (the tests that ask for the tiled path themselves get the
# 4x4 one of other GPUs; the full-width fixture has a tiled case of its own in the first run).
BAYESDEPTH_CONV_PATH=tiled BAYESDEPTH_REGISTER_TILE=8x8 cargo nextest run --no-fail-fast \
  -E 'test(/kernels::/) | test(/network::tiny/) | test(/network::memory/) | test(/bayes::/) | test(/limits::/) | test(/session::/) | package(bayesdepth-cli)'
mark "tiled path"
# Winograd convs (3x3 stride-1 layers as input transform, GEMM, output transform): the
# tests that run convs and the network again with F(4x4, 3x3) forced, as the tiled path's,
# and the PyTorch fixtures with F(2x2, 3x3) (the kernel tests run both tiles on every path
# in every run); then one wrong coefficient in each transform matrix must fail the kernel
# tests (scripts/mutate_winograd.sh, about 2 minutes).
BAYESDEPTH_WINOGRAD=f4 cargo nextest run --no-fail-fast \
  -E 'test(/kernels::/) | test(/network::/) | test(/bayes::/) | test(/limits::/) | test(/session::/) | package(bayesdepth-cli)'
mark "Winograd F4"
BAYESDEPTH_WINOGRAD=f2 cargo nextest run -p bayesdepth --no-fail-fast -E 'test(/network::/)'
mark "Winograd F2"
# And with them off: where the profile runs Winograd convs by default (lavapipe of Mesa 23 and
# later, and of Mesa 22 on an AVX2 machine without AVX-512, as an AMD EPYC CI runner), the
# PyTorch fixtures and the predictor on the direct convs alone.
BAYESDEPTH_WINOGRAD=off cargo nextest run -p bayesdepth --no-fail-fast -E 'test(/network::/) | test(/bayes::/)'
mark "Winograd off"
bash scripts/mutate_winograd.sh
mark "Winograd mutations"
# The Python package (python/): a wheel built with maturin, installed into the same
# environment, tested against the CLI's npy files; its Ray module on a local cluster of two
# workers (ray is in the environment: a missing one fails the test rather than skipping it).
bash scripts/python.sh > /dev/null
mark "Python package build"
BAYESDEPTH_REQUIRE_RAY=1 "$python" -m pytest -q python/tests
mark "Python package tests"
# The browser build: web/index.html in headless Chromium (WebGPU on SwiftShader) against
# the native CLI's npy files.
bash scripts/test_web.sh
mark "browser tests"
# The host-application example: its own device, bayesdepth's output consumed on the GPU.
cargo run --quiet --example host_app -- tests/fixtures/tiny.safetensors target/host_app_uncertainty.png
# Two cameras on one model in two threads, the weights on the device once.
cargo run --quiet --example two_cameras
mark "examples"
