#!/usr/bin/env python3
"""Winograd convs by tile grid, build against build, on a noisy host: runs `bayesdepth bench
--profile` (one batch of 4 at 192x256, the full-width synthetic network) with each binary in
turn, ROUNDS times, and prints per run the Winograd convs of each grid size at 192x256 with
F4 (layer 1's 12 x 16 grids, the 6 x 8 grids, the 3 x 4 grids) as a fraction of the direct
convs' time in the same run, which no change to the Winograd GEMM touches: a neighbour's load
slows both. The environment picks the tile and the Mesa (BAYESDEPTH_WINOGRAD,
VK_ICD_FILENAMES; Mesa 25's default runs F4 on all three groups).

    python3 scripts/winograd_grids_ab.py ROUNDS BIN [BIN ...]

Only the standard library (and profile_ab.py beside it, whose parser it uses).
"""

import statistics
import sys

from profile_ab import profile

GROUPS = {
    "12x16 grids": ["enc.layer1.0.conv1", "enc.layer1.0.conv2", "enc.layer1.1.conv1",
                    "enc.layer1.1.conv2", "dec.iconv2"],
    "6x8 grids": ["enc.layer2.0.conv2", "enc.layer2.1.conv1", "enc.layer2.1.conv2",
                  "dec.iconv3", "dec.upconv2"],
    "3x4 grids": ["enc.layer3.0.conv2", "enc.layer3.1.conv1", "enc.layer3.1.conv2",
                  "dec.iconv4", "dec.upconv3"],
}
# Convs that run direct on every setting but a forced tile (stride 2; 16 and 32 channels on
# Mesa 25's Auto, whose F2 takes the 6x8 convs of 256 channels and more).
DIRECT = ["enc.layer2.0.conv1", "enc.layer3.0.conv1", "enc.layer4.0.conv1", "dec.iconv1",
          "dec.upconv1", "dec.iconv0", "dec.upconv0"]


def main():
    rounds, binaries = int(sys.argv[1]), sys.argv[2:]
    fractions = {b: [] for b in binaries}
    for r in range(1, rounds + 1):
        for b in binaries:
            t, _ = profile(b, 4, "192x256", [])
            direct = sum(t[k] for k in DIRECT)
            row = [sum(t[k] for k in names) / direct for names in GROUPS.values()]
            fractions[b].append(row)
            shown = ", ".join(f"{g} {f:.3f}" for g, f in zip(GROUPS, row))
            print(f"round {r} {b}: direct convs {direct:.1f} ms; of them: {shown}", flush=True)
    for b in binaries:
        medians = [statistics.median(row[i] for row in fractions[b]) for i in range(len(GROUPS))]
        print(f"{b} median: " + ", ".join(f"{g} {m:.3f}" for g, m in zip(GROUPS, medians)))


if __name__ == "__main__":
    main()
