"""Export a trained DepthNet to the safetensors format of docs/specification.md section 6 (schema version 1,
documented in docs/weights_format.md): BatchNorm folded into the convolutions, f32 or f16,
metadata under the key `bayesdepth`. Several checkpoints make an ensemble, written as one file
with `member.{i}.` prefixes.

    python weights_tools/export.py CKPT.pt [CKPT.pt ...] --out model.safetensors [--f16]

A checkpoint is what train.py saves: {"config": Config as dict, "state_dict": ...}.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from safetensors.numpy import save_file

from model import Config, DepthNet

FORMAT = 1


def _fold(conv, bn):
    """conv (no bias) followed by eval-mode BatchNorm -> (weight, bias) of one conv."""
    w = conv.weight.detach().double()
    scale = bn.weight.detach().double() / torch.sqrt(bn.running_var.double() + bn.eps)
    bias = bn.bias.detach().double() - bn.running_mean.double() * scale
    if conv.bias is not None:
        bias = bias + conv.bias.detach().double() * scale
    return (w * scale.view(-1, 1, 1, 1)).float().numpy(), bias.float().numpy()


def fold(model: DepthNet) -> dict[str, np.ndarray]:
    """The inference tensors of a model, BatchNorm folded, named as in the schema."""
    out = {}
    e = model.enc
    out["enc.conv1.weight"], out["enc.conv1.bias"] = _fold(e.conv1, e.bn1)
    for li, layer in enumerate((e.layer1, e.layer2, e.layer3, e.layer4), start=1):
        for bi, blk in enumerate(layer):
            p = f"enc.layer{li}.{bi}"
            out[f"{p}.conv1.weight"], out[f"{p}.conv1.bias"] = _fold(blk.conv1, blk.bn1)
            out[f"{p}.conv2.weight"], out[f"{p}.conv2.bias"] = _fold(blk.conv2, blk.bn2)
            if blk.downsample is not None:
                out[f"{p}.downsample.weight"], out[f"{p}.downsample.bias"] = _fold(blk.downsample[0], blk.downsample[1])
    for i in range(4, -1, -1):
        for kind in ("upconv", "iconv"):
            conv = getattr(model.dec, f"{kind}{i}")
            out[f"dec.{kind}{i}.weight"] = conv.weight.detach().float().numpy()
            out[f"dec.{kind}{i}.bias"] = conv.bias.detach().float().numpy()
    out["dec.head0.weight"] = model.dec.head0.weight.detach().float().numpy()
    out["dec.head0.bias"] = model.dec.head0.bias.detach().float().numpy()
    return {k: np.ascontiguousarray(v) for k, v in out.items()}


def metadata(cfg: Config, members: int = 1) -> dict[str, str]:
    meta = cfg.metadata()
    meta["format"] = FORMAT
    if members > 1:
        meta["members"] = members
    return {"bayesdepth": json.dumps(meta, sort_keys=True)}


def write(path: str, models: list[DepthNet], f16: bool = False):
    """Writes one model, or an ensemble of models with equal configs (prefixes `member.{i}.`)."""
    cfg = models[0].cfg
    for m in models[1:]:
        if (m.cfg.enc, m.cfg.dec, m.cfg.height, m.cfg.width) != (cfg.enc, cfg.dec, cfg.height, cfg.width):
            raise ValueError("ensemble members must share widths and input size")
    tensors = {}
    for i, m in enumerate(models):
        prefix = f"member.{i}." if len(models) > 1 else ""
        for k, v in fold(m).items():
            tensors[prefix + k] = v.astype(np.float16) if f16 else v
    save_file(tensors, path, metadata=metadata(cfg, len(models)))


def load_checkpoint(path: str) -> DepthNet:
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    cfg = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in ckpt["config"].items()})
    model = DepthNet(cfg)
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--f16", action="store_true", help="store weights as f16")
    args = ap.parse_args()
    write(args.out, [load_checkpoint(c) for c in args.checkpoints], f16=args.f16)


if __name__ == "__main__":
    main()
