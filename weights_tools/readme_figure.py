"""The README picture: input, colormapped depth and colormapped total standard deviation, one
row per image, from the outputs of `bayesdepth predict`, with column titles and a colour bar
with its range (read from the PNGs' text chunks) under each map.

    python weights_tools/readme_figure.py --pred out/demo --out docs/demo.png \\
        examples/images/room_000003.png examples/images/room_000100.png
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from PIL import Image

import figure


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
        row = [figure.Panel(np.asarray(Image.open(path).convert("RGB")))]
        for kind in ("depth_color", "uncertainty_color"):
            png = Image.open(os.path.join(args.pred, f"{stem}_{kind}.png"))
            # The CLI writes the range its colours span into the PNG's text chunks.
            lo, hi = float(png.text["bayesdepth.min"]), float(png.text["bayesdepth.max"])
            row.append(figure.Panel(np.asarray(png.convert("RGB")), lo, hi, "m"))
        rows.append(row)
    fig = figure.grid(rows, ["Input", "Depth [m]", "Total std [m]"], scale=args.scale,
                      row_labels=[os.path.splitext(os.path.basename(p))[0] for p in args.images])
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.save(args.out)


if __name__ == "__main__":
    main()
