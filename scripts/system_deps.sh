#!/usr/bin/env bash
# Installs what bayesdepth needs from Debian on a machine without a GPU: Mesa's lavapipe
# (Vulkan on the CPU) and libusb (for Open3D's wheel); with `web`, also Chromium (WebGPU on SwiftShader, for
# scripts/test_web.sh) and Node.js with npm where there is no `node`. Installs only what is
# missing; needs root (or sudo) then.
set -euo pipefail
want=()
dpkg -s mesa-vulkan-drivers > /dev/null 2>&1 || want+=(mesa-vulkan-drivers)
# Open3D's wheel (weights_tools/requirements.txt) links libusb.
dpkg -s libusb-1.0-0 > /dev/null 2>&1 || want+=(libusb-1.0-0)
if [ "${1:-}" = web ]; then
  command -v chromium > /dev/null || want+=(chromium)
  command -v node > /dev/null || want+=(nodejs)
  command -v npm > /dev/null || want+=(npm)
fi
if [ "${#want[@]}" = 0 ]; then
  exit 0
fi
sudo=""
if [ "$(id -u)" != 0 ]; then sudo="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq "${want[@]}" > /dev/null
