"""Times the reference PyTorch model on the CPU, for a side-by-side ratio with
`bayesdepth bench` (DESIGN section 11). Random weights (timing does not depend on them).

    python weights_tools/bench_torch.py --widths paper --size 192x256 --runs 5 [--threads 2]

Prints and (with --json) writes the median, min and max latency of one forward pass in
inference mode, dropout active at the CEnc sites with torch's RNG (what an MC pass costs).
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from model import DEC_PAPER, ENC_PAPER, Config, DepthNet, TorchDropper
from train import DEC_DEMO, ENC_DEMO

WIDTHS = {"paper": (ENC_PAPER, DEC_PAPER), "demo": (ENC_DEMO, DEC_DEMO)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--widths", choices=sorted(WIDTHS), default="paper")
    ap.add_argument("--size", default="192x256")
    ap.add_argument("--variant", default="CEnc")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--json")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.split("x"))
    enc, dec = WIDTHS[args.widths]
    cfg = Config.with_variant(args.variant, 0.3, enc=enc, dec=dec, height=h, width=w)
    model = DepthNet(cfg).eval()
    x = torch.randn(1, 3, h, w)
    dropper = TorchDropper() if cfg.sites else None
    with torch.inference_mode():
        model(x, dropper)
        times = []
        for _ in range(args.runs):
            t = time.perf_counter()
            model(x, dropper)
            times.append(time.perf_counter() - t)
    times.sort()
    out = {"framework": f"pytorch {torch.__version__} cpu", "threads": torch.get_num_threads(), "widths": args.widths,
           "height": h, "width": w, "median_s": times[len(times) // 2], "min_s": times[0], "max_s": times[-1]}
    print(f"pytorch {torch.__version__} on the CPU ({out['threads']} threads), {args.widths} widths, {h}x{w}: "
          f"median {out['median_s'] * 1e3:.1f} ms, min {out['min_s'] * 1e3:.1f}, max {out['max_s'] * 1e3:.1f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
