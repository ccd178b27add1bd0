#!/usr/bin/env bash
# Creates the Python environment for weights_tools at weights_tools/.venv (or $BAYESDEPTH_VENV)
# and installs weights_tools/requirements.txt into it. Safe to run again: it only installs what
# is missing. Prints the path of the environment's python on its last line.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="${BAYESDEPTH_VENV:-$here/.venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$here/requirements.txt"
echo "$venv/bin/python"
