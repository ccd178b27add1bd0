#!/usr/bin/env bash
# Installs what bayesdepth needs from Debian on a machine without a GPU: Mesa's lavapipe
# (Vulkan on the CPU). Does nothing when it is already there; needs root (or sudo) otherwise.
set -euo pipefail
if dpkg -s mesa-vulkan-drivers >/dev/null 2>&1; then
  exit 0
fi
sudo=""
if [ "$(id -u)" != 0 ]; then sudo="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$sudo apt-get update -qq
$sudo apt-get install -y -qq mesa-vulkan-drivers >/dev/null
