"""Times the reference PyTorch model, for a side-by-side ratio with `bayesdepth bench`
(docs/specification.md section 11). Random weights (timing does not depend on them).

    python weights_tools/bench_torch.py --widths paper --size 192x256 --runs 5 [--threads 2]
    python weights_tools/bench_torch.py --device cuda --batch 32 --variant CDec
    python weights_tools/bench_torch.py --profile --runs 9

Prints and (with --json) writes the median, min and max latency of one forward pass of a
batch in inference mode, dropout active at the variant's sites with torch's RNG (what a batch
of MC passes costs). On CUDA: fp32, cudnn.benchmark on, timed with CUDA events after warm-up.

With --profile (CPU only) each piece of the network is timed on its own too, between the
model's ticks (`DepthNet.forward`), under the name of the bayesdepth kernel that computes it,
and the fastest time of each over the runs is printed (and written under "profile"): what
scripts/profile_vs_torch.py sets beside `bayesdepth bench --profile`.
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
    ap.add_argument("--device", default="cpu", help="cpu or cuda")
    ap.add_argument("--batch", type=int, default=1, help="samples per forward pass")
    ap.add_argument("--profile", action="store_true", help="time each piece too (CPU only)")
    ap.add_argument("--json")
    args = ap.parse_args()
    if args.profile and args.device != "cpu":
        ap.error("--profile times the pieces by the host's clock: CPU only")
    if args.threads:
        torch.set_num_threads(args.threads)
    h, w = (int(v) for v in args.size.split("x"))
    enc, dec = WIDTHS[args.widths]
    cfg = Config.with_variant(args.variant, 0.3, enc=enc, dec=dec, height=h, width=w)
    device = torch.device(args.device)
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
    model = DepthNet(cfg).eval().to(device)
    x = torch.randn(args.batch, 3, h, w, device=device)
    dropper = TorchDropper() if cfg.sites else None
    with torch.inference_mode():
        for _ in range(3 if device.type == "cuda" else 1):
            model(x, dropper)
        times = []
        pieces = Pieces() if args.profile else None
        for _ in range(args.runs):
            if device.type == "cuda":
                start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
                start.record()
                model(x, dropper)
                end.record()
                torch.cuda.synchronize()
                times.append(start.elapsed_time(end) / 1e3)
            else:
                t = time.perf_counter()
                model(x, dropper, tick=pieces.start(t) if pieces else None)
                times.append(time.perf_counter() - t)
    times.sort()
    where = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    out = {"framework": f"pytorch {torch.__version__} {where}", "device": args.device, "threads": torch.get_num_threads(),
           "widths": args.widths, "variant": args.variant, "batch": args.batch,
           "height": h, "width": w, "median_s": times[len(times) // 2], "min_s": times[0], "max_s": times[-1]}
    on = f"on {where}" if device.type == "cuda" else f"on the CPU ({out['threads']} threads)"
    print(f"pytorch {torch.__version__} {on}, {args.widths} widths, {h}x{w}, batch {args.batch}, {args.variant}: "
          f"median {out['median_s'] * 1e3:.1f} ms, min {out['min_s'] * 1e3:.1f}, max {out['max_s'] * 1e3:.1f}")
    if pieces:
        out["profile"] = pieces.fastest
        print(f"{'piece':<28}{'ms':>8}   (the fastest of {args.runs} runs)")
        for name, seconds in pieces.fastest.items():
            print(f"{name:<28}{seconds * 1e3:>8.2f}")
        print(f"{'sum of the fastest':<28}{sum(pieces.fastest.values()) * 1e3:>8.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)


class Pieces:
    """The fastest time of each named piece of a forward pass over the runs: a piece is the
    time from the previous tick (or the run's start) to its own."""

    def __init__(self):
        self.fastest = {}

    def start(self, t):
        last = [t]

        def tick(name):
            now = time.perf_counter()
            self.fastest[name] = min(now - last[0], self.fastest.get(name, float("inf")))
            last[0] = now

        return tick


if __name__ == "__main__":
    main()
