"""Golden data for the Rust tests, from the reference PyTorch model (fixed seeds: running it
twice writes byte-identical files).

    python weights_tools/make_fixtures.py                       # tests/fixtures/ (committed)
    python weights_tools/make_fixtures.py --full --out DIR      # full width at 192x256 (CI)

Writes, for a model PREFIX (`tiny`: widths 8-64 / 4-64 at 64x96; `full`: the paper's widths at
192x256):
  PREFIX.safetensors           the exported model (metadata: CEnc, p = 0.3)
  PREFIX_input_rgb.npy         u8 H x W x 3, the input image (already at the model's size)
  PREFIX_input.npy             f32 3 x H x W, the normalized network input
  PREFIX_{case}_d.npy, _b.npy  f32 H x W, depth and Laplace scale of one pass, for the cases in
                               fixtures.json (dropout off; CEnc p=0.3 and CDec p=0.5 at a seed
                               and pass index; the BatchNorm-folded model, as the GPU runs it)
  PREFIX_moments.npy           f32 4 x H x W: depth, epistemic, aleatoric, total over 8 CEnc
                               passes 0..7 (c = 2), computed in f64 from the per-pass outputs
  PREFIX.json                  what each case is (variant, sites, p, seed, pass)
The per-pass outputs come from the unfolded model (BatchNorm in eval mode); the folded
functional model in reference.py agrees with it to ~1e-6 (tested in tests/test_export.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np
import torch

import export
from model import DEC_PAPER, DEC_TINY, ENC_PAPER, ENC_TINY, VARIANTS, Config, DepthNet, PhiloxDropper, normalize, randomize_
from reference import moments

SEED = 0x5EED_0000_0000_0007
PASS_INDEX = 5
MOMENT_PASSES = 8


def synthetic_image(h: int, w: int, seed: int) -> np.ndarray:
    """A deterministic u8 image with structure at several scales (gradients, blobs, noise)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    img = np.zeros((h, w, 3))
    for c in range(3):
        fx, fy = rng.uniform(1, 6, 2)
        img[..., c] = 128 + 60 * np.sin(2 * np.pi * fx * x / w + c) * np.cos(2 * np.pi * fy * y / h)
        img[..., c] += 40 * (x / w - 0.5) * (c - 1)
    img += rng.normal(0, 12, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def build(enc, dec, h, w, seed):
    cfg = Config.with_variant("CEnc", 0.3, enc=enc, dec=dec, height=h, width=w)
    rgb = synthetic_image(h, w, seed)
    x = normalize(rgb, cfg)
    model = randomize_(DepthNet(cfg), seed, calibration_input=x)
    return cfg, model, rgb, x


def run_case(model: DepthNet, x, variant: str, p: float, seed: int | None, pass_index: int | None):
    model.cfg = dataclasses.replace(model.cfg, variant=variant, sites=tuple(VARIANTS[variant]), p=p)
    dropper = PhiloxDropper(seed, pass_index) if variant != "none" else None
    with torch.no_grad():
        d, b = model(x, dropper)[0]
    return d[0, 0].numpy().astype(np.float32), b[0, 0].numpy().astype(np.float32)


def write_fixtures(out_dir: str, prefix: str, enc, dec, h: int, w: int, seed: int, with_moments: bool):
    torch.manual_seed(0)
    torch.set_num_threads(1)
    os.makedirs(out_dir, exist_ok=True)
    cfg, model, rgb, x = build(enc, dec, h, w, seed)
    export.write(os.path.join(out_dir, f"{prefix}.safetensors"), [model])
    save = lambda name, arr: np.save(os.path.join(out_dir, f"{prefix}_{name}.npy"), arr)
    save("input_rgb", rgb)
    save("input", x[0].numpy().astype(np.float32))
    cases = {
        "off": ("none", 0.0, None, None),
        "cenc": ("CEnc", 0.3, SEED, PASS_INDEX),
        "cdec": ("CDec", 0.5, SEED, PASS_INDEX),
    }
    meta = {"model": f"{prefix}.safetensors", "height": h, "width": w, "cases": {}}
    for name, (variant, p, s, pi) in cases.items():
        d, b = run_case(model, x, variant, p, s, pi)
        save(f"{name}_d", d)
        save(f"{name}_b", b)
        meta["cases"][name] = {"variant": variant, "sites": VARIANTS[variant], "p": p, "seed": s, "pass": pi}
    if with_moments:
        samples = [run_case(model, x, "CEnc", 0.3, SEED, m) for m in range(MOMENT_PASSES)]
        save("moments", moments(samples, c=2.0).astype(np.float32))
        meta["moments"] = {"variant": "CEnc", "p": 0.3, "seed": SEED, "passes": MOMENT_PASSES, "aleatoric_c": 2.0}
    with open(os.path.join(out_dir, f"{prefix}.json"), "w") as f:
        json.dump(meta, f, indent=1, sort_keys=True)
        f.write("\n")


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "fixtures"))
    ap.add_argument("--full", action="store_true", help="the paper's widths at 192x256 instead of the tiny model")
    args = ap.parse_args()
    if args.full:
        write_fixtures(args.out, "full", ENC_PAPER, DEC_PAPER, 192, 256, seed=11, with_moments=False)
    else:
        write_fixtures(args.out, "tiny", ENC_TINY, DEC_TINY, 64, 96, seed=3, with_moments=True)


if __name__ == "__main__":
    main()
