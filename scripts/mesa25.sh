#!/usr/bin/env bash
# Mesa 25's lavapipe beside the system's Mesa 22.3, without replacing it: downloads Debian
# bookworm-backports' mesa-vulkan-drivers (25.0.7, built against the LLVM 15 that Debian 12
# already has), extracts it under target/mesa25/ and writes an ICD file there whose library
# path is absolute. Prints that ICD file's path last: point VK_ICD_FILENAMES at it to run
# anything on Mesa 25, e.g.
#   VK_ICD_FILENAMES="$(bash scripts/mesa25.sh | tail -n 1)" target/release/bayesdepth info
# The backports suite is added to apt's sources only for the download (a file of its own,
# removed again). Needs root, like scripts/system_deps.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
version="${MESA25_VERSION:-25.0.7-2~bpo12+1}"
dir="$PWD/target/mesa25"
lib="$dir/root/usr/lib/x86_64-linux-gnu/libvulkan_lvp.so"
icd="$dir/lvp_icd.json"
if [ ! -f "$lib" ]; then
  mkdir -p "$dir"
  sources=/etc/apt/sources.list.d/bayesdepth-backports.sources
  sudo=""
  [ "$(id -u)" = 0 ] || sudo=sudo
  printf 'Types: deb\nURIs: http://deb.debian.org/debian\nSuites: bookworm-backports\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
    | $sudo tee "$sources" > /dev/null
  trap '$sudo rm -f "$sources"; $sudo apt-get update -qq > /dev/null 2>&1 || true' EXIT
  $sudo apt-get update -qq > /dev/null
  # As root, apt downloads unsandboxed into a folder its _apt user cannot write (a warning).
  (cd "$dir" && apt-get download -qq "mesa-vulkan-drivers=$version" 2> /dev/null)
  dpkg-deb -x "$dir"/mesa-vulkan-drivers_*.deb "$dir/root"
fi
# What the Debian package's own ICD file says, with the library where it was extracted.
api="$(sed -n 's/.*"api_version": *"\([^"]*\)".*/\1/p' "$dir"/root/usr/share/vulkan/icd.d/lvp_icd*.json | head -n 1)"
printf '{"ICD": {"api_version": "%s", "library_path": "%s"}, "file_format_version": "1.0.0"}\n' \
  "${api:-1.4.305}" "$lib" > "$icd"
echo "$icd"
