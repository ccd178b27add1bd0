#!/usr/bin/env bash
# Winograd stages, build against build: runs `bench --profile` (one batch of 4 at 192x256 on
# the full-width synthetic network) with each binary in turn, ROUNDS times, and prints per run
# the FMA probe, the profile's total and each stage (input transform, GEMM, output
# transform) summed over the Winograd convs. The environment picks the tile and the Mesa
# (BAYESDEPTH_WINOGRAD, VK_ICD_FILENAMES). Against the stages a change leaves alone, the one
# it changes stays readable on a noisy host. The profile is read by profile_ab.py's parser.
#   bash scripts/winograd_stages.sh ROUNDS BIN [BIN ...]
set -euo pipefail
PYTHONPATH="$(dirname "$0")${PYTHONPATH:+:$PYTHONPATH}" python3 - "$@" <<'PY'
import re
import sys

from profile_ab import STAGE, parse, profile_output

rounds, binaries = int(sys.argv[1]), sys.argv[2:]
for r in range(1, rounds + 1):
    for binary in binaries:
        out = profile_output(binary, 4, "192x256", [])
        kernels, total = parse(out)
        fma = re.search(r"^fma probe: *([\d.]+)", out, re.M)
        stage = lambda name: sum(ms for k, ms in kernels.items() if k.endswith(STAGE + name))
        print(f"round {r} {binary}: fma {fma.group(1) if fma else '?'} total {total}  "
              f"input {stage('input transform'):.1f} gemm {stage('gemm'):.1f} "
              f"output {stage('output transform'):.1f}")
PY
