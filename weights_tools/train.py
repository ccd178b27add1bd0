"""Train a resnet18-unet on a dataset folder (docs/specification.md section 9) with the Laplace negative
log-likelihood at 4 scales (each head upsampled to the input size, averaged over scales),
on the CPU, and export it (BatchNorm folded) to safetensors.

    python weights_tools/train.py --data data/synth-train --variant CEnc --p 0.2 \\
        --epochs 8 --seed 0 --out models/demo_cenc.safetensors
    python weights_tools/train.py ... --variant none --seeds 0 1 2 --out models/ensemble.safetensors

Several --seeds train one member each (same data and budget) and write one ensemble file.
Deterministic for a given seed and thread count (--threads, default 2).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

import export
from model import Config, DepthNet, TorchDropper

ENC_DEMO = (16, 16, 32, 64, 96)
DEC_DEMO = (8, 16, 32, 48, 96)


def load_dataset(root: str):
    """(rgb u8 N x H x W x 3, depth f32 N x H x W in metres, 0 = missing)."""
    names = sorted(os.listdir(os.path.join(root, "rgb")))
    rgb = np.stack([np.array(Image.open(os.path.join(root, "rgb", n)).convert("RGB")) for n in names])
    depth = np.stack([np.array(Image.open(os.path.join(root, "depth", n))).astype(np.float32) / 1000.0 for n in names])
    return rgb, depth


def prepare(rgb, depth, cfg: Config):
    """Network inputs (normalized, model size) and targets (nearest-resized depth)."""
    x = torch.from_numpy(rgb).permute(0, 3, 1, 2).float()
    x = F.interpolate(x, size=(cfg.height, cfg.width), mode="bilinear", align_corners=False, antialias=False)
    mean = torch.tensor(cfg.mean).view(1, 3, 1, 1)
    std = torch.tensor(cfg.std).view(1, 3, 1, 1)
    x = (x / 255.0 - mean) / std
    y = F.interpolate(torch.from_numpy(depth)[:, None], size=(cfg.height, cfg.width), mode="nearest")
    return x, y


def laplace_nll(outputs, target):
    """Mean over scales of the mean over valid pixels of |t - d| / b + log b."""
    valid = target > 0
    losses = []
    for d, b in outputs.values():
        d = F.interpolate(d, size=target.shape[2:], mode="bilinear", align_corners=False)
        b = F.interpolate(b, size=target.shape[2:], mode="bilinear", align_corners=False)
        nll = (target - d).abs() / b + torch.log(b)
        losses.append(nll[valid].mean())
    return sum(losses) / len(losses)


def train_one(cfg: Config, x, y, epochs: int, seed: int, batch: int, lr: float, log=print):
    """Trains one member from scratch (Adam, one-cycle schedule, flips and brightness jitter)."""
    torch.manual_seed(seed)
    model = DepthNet(cfg)
    with torch.no_grad():
        # Start near a plausible depth (softplus^-1(3 m)) and scale (b = 1 m).
        for s in range(4):
            head = getattr(model.dec, f"head{s}")
            head.bias[0] = float(np.log(np.expm1(3.0)))
            head.bias[1] = 0.0
    dropper = TorchDropper() if cfg.p > 0 and cfg.sites else None
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    n = x.shape[0]
    steps = epochs * (n // batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    g = torch.Generator().manual_seed(seed)
    step, start = 0, time.time()
    for epoch in range(epochs):
        model.train()
        perm = torch.randperm(n, generator=g)
        total = 0.0
        for i in range(n // batch):
            idx = perm[i * batch : (i + 1) * batch]
            xb, yb = x[idx].clone(), y[idx].clone()
            flip = torch.rand(batch, generator=g) < 0.5
            xb[flip] = xb[flip].flip(-1)
            yb[flip] = yb[flip].flip(-1)
            gain = 1.0 + 0.4 * (torch.rand(batch, 1, 1, 1, generator=g) - 0.5)
            xb = xb * gain + (gain - 1.0) * 2.0  # brightness jitter in normalized units
            out = model(xb, dropper, scales=(0, 1, 2, 3))
            loss = laplace_nll(out, yb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item()
            step += 1
        log(f"seed {seed} epoch {epoch + 1}/{epochs}: loss {total / (n // batch):.4f} ({time.time() - start:.0f} s)", flush=True)
    model.eval()
    return model


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True, help="the exported .safetensors")
    ap.add_argument("--variant", default="none")
    ap.add_argument("--p", type=float, default=0.0)
    ap.add_argument("--mode", default="element", choices=["element", "channel"])
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--height", type=int, default=96)
    ap.add_argument("--width", type=int, default=128)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--f16", action="store_true", help="store the weights as f16")
    ap.add_argument("--checkpoint-dir", help="also save each member as a checkpoint here (export.py merges them)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = Config.with_variant(args.variant, args.p, enc=ENC_DEMO, dec=DEC_DEMO, height=args.height, width=args.width, mode=args.mode)
    rgb, depth = load_dataset(args.data)
    x, y = prepare(rgb, depth, cfg)
    print(f"{x.shape[0]} training images at {cfg.height}x{cfg.width}, widths {cfg.enc} / {cfg.dec}, {args.variant} p={args.p}")
    start = time.time()
    models = []
    for s in args.seeds:
        m = train_one(cfg, x, y, args.epochs, s, args.batch, args.lr)
        models.append(m)
        if args.checkpoint_dir:
            os.makedirs(args.checkpoint_dir, exist_ok=True)
            stem = os.path.splitext(os.path.basename(args.out))[0]
            torch.save({"config": dataclasses.asdict(cfg), "state_dict": m.state_dict()}, os.path.join(args.checkpoint_dir, f"{stem}_seed{s}.pt"))
    minutes = (time.time() - start) / 60
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    export.write(args.out, models, f16=args.f16)
    info = {
        "command": "python weights_tools/train.py " + " ".join(
            f"--{k.replace('_', '-')} {' '.join(map(str, v)) if isinstance(v, list) else v}" if not isinstance(v, bool) else (f"--{k}" if v else "")
            for k, v in vars(args).items()
        ).replace("  ", " ").strip(),
        "minutes": round(minutes, 1),
        "train_images": int(x.shape[0]),
        "torch": torch.__version__,
    }
    with open(os.path.splitext(args.out)[0] + ".train.json", "w") as f:
        json.dump(info, f, indent=1)
        f.write("\n")
    print(f"wrote {args.out} after {minutes:.1f} min")


if __name__ == "__main__":
    main()
