"""The README picture: input, colormapped depth and colormapped total standard deviation, one
row per image, from the outputs of `bayesdepth predict`.

    python weights_tools/readme_figure.py --pred out/demo --out docs/demo.png \\
        examples/images/room_000003.png examples/images/room_000100.png
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from PIL import Image


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("images", nargs="+")
    ap.add_argument("--pred", required=True, help="the --out folder of bayesdepth predict")
    ap.add_argument("--out", required=True)
    ap.add_argument("--scale", type=int, default=2)
    args = ap.parse_args()
    rows = []
    for path in args.images:
        stem = os.path.splitext(os.path.basename(path))[0]
        tiles = [Image.open(path).convert("RGB")]
        tiles += [Image.open(os.path.join(args.pred, f"{stem}_{k}.png")).convert("RGB") for k in ("depth_color", "uncertainty_color")]
        rows.append(np.concatenate([np.asarray(t) for t in tiles], axis=1))
    fig = Image.fromarray(np.concatenate(rows, axis=0))
    fig = fig.resize((fig.width * args.scale, fig.height * args.scale), Image.NEAREST)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.save(args.out)


if __name__ == "__main__":
    main()
