#!/usr/bin/env bash
# Installs what bayesdepth needs from Debian on a machine without a GPU: Mesa's lavapipe
# (Vulkan on the CPU) and libusb (for Open3D's wheel); with `web`, also Chromium (WebGPU on SwiftShader, for
# scripts/test_web.sh) and Node.js with npm where there is no `node`. Installs only what is
# missing; needs root (or sudo) then.
# The lavapipe is Debian 12's own, Mesa 22.3, which the measurements favour: on the AMD EPYC
# the paper's pass at 192x256 took 185-204 ms on it and 274-525 ms on Mesa 25.0.7 (each at
# its own pixels a lane), a cold start with the shader cache off 32.8 s against 31.7 s
# (docs/perf/amd-epyc-zen3/pixels.txt, scripts/bench_pixels.sh). With `mesa25`, Mesa 25 is
# fetched as well, beside it (scripts/mesa25.sh; the system's stays the default), and the
# ICD file that chooses it through VK_ICD_FILENAMES is printed last.
#   bash scripts/system_deps.sh [web] [mesa25]
set -euo pipefail
cd "$(dirname "$0")/.."
web=no
mesa25=no
for arg in "$@"; do
  case "$arg" in
    web) web=yes ;;
    mesa25) mesa25=yes ;;
    *) echo "system_deps.sh: unknown argument \`$arg\` (web, mesa25)" >&2; exit 2 ;;
  esac
done
want=()
dpkg -s mesa-vulkan-drivers > /dev/null 2>&1 || want+=(mesa-vulkan-drivers)
# Open3D's wheel (weights_tools/requirements.txt) links libusb.
dpkg -s libusb-1.0-0 > /dev/null 2>&1 || want+=(libusb-1.0-0)
if [ "$web" = yes ]; then
  command -v chromium > /dev/null || want+=(chromium)
  command -v node > /dev/null || want+=(nodejs)
  command -v npm > /dev/null || want+=(npm)
fi
if [ "${#want[@]}" != 0 ]; then
  sudo=""
  if [ "$(id -u)" != 0 ]; then sudo="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq "${want[@]}" > /dev/null
fi
if [ "$mesa25" = yes ]; then
  bash scripts/mesa25.sh
fi
