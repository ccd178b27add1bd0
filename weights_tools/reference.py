"""The exported (BatchNorm-folded) network as plain functional PyTorch: the definition the
Rust executor must match, op for op. Reads the tensors of one member as written by export.py.
"""

from __future__ import annotations

import json

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.numpy import load_file

from model import Config, depth_activation, scale_activation


def load(path: str):
    """(tensors as torch f32, Config, members) of a weight file."""
    from safetensors import safe_open

    with safe_open(path, "np") as f:
        meta = json.loads(f.metadata()["bayesdepth"])
    raw = load_file(path)
    members = meta.get("members", 1)
    tensors = [{} for _ in range(members)]
    for k, v in raw.items():
        if members > 1:
            _, i, name = k.split(".", 2)
            tensors[int(i)][name] = torch.from_numpy(v.astype(np.float32))
        else:
            tensors[0][k] = torch.from_numpy(v.astype(np.float32))
    t = tensors[0]
    enc = [t["enc.conv1.weight"].shape[0]] + [t[f"enc.layer{l}.0.conv1.weight"].shape[0] for l in range(1, 5)]
    dec = [t[f"dec.upconv{i}.weight"].shape[0] for i in range(5)]
    return tensors, Config.from_metadata(meta, enc, dec), members


def forward(t: dict, cfg: Config, x: torch.Tensor, dropper=None):
    """(d, b) at full resolution from folded tensors `t`."""

    def site(v, s):
        if dropper is None or s not in cfg.sites or cfg.p == 0.0:
            return v
        return dropper(v, s, cfg.p, cfg.mode)

    def conv(v, name, stride=1, pad=0, reflect=False):
        if reflect and pad:
            v = F.pad(v, (pad,) * 4, mode="reflect")
            pad = 0
        return F.conv2d(v, t[f"{name}.weight"], t[f"{name}.bias"], stride, pad)

    f0 = site(F.relu(conv(x, "enc.conv1", 2, 3)), 0)
    feats = [f0]
    v = F.max_pool2d(f0, 3, 2, 1)
    s = 1
    for l in range(1, 5):
        for b in range(2):
            p = f"enc.layer{l}.{b}"
            stride = 2 if (l > 1 and b == 0) else 1
            y = site(F.relu(conv(v, f"{p}.conv1", stride, 1)), s)
            z = conv(y, f"{p}.conv2", 1, 1)
            short = conv(v, f"{p}.downsample", stride, 0) if f"{p}.downsample.weight" in t else v
            v = site(F.relu(z + short), s + 1)
            s += 2
        feats.append(v)
    v = feats[4]
    s = 17
    for i in range(4, -1, -1):
        v = site(F.elu(conv(v, f"dec.upconv{i}", 1, 1, True)), s)
        v = F.interpolate(v, scale_factor=2, mode="nearest")
        if i > 0:
            v = torch.cat([v, feats[i - 1]], 1)
        v = site(F.elu(conv(v, f"dec.iconv{i}", 1, 1, True)), s + 1)
        s += 2
    o = conv(v, "dec.head0", 1, 1, True)
    return depth_activation(cfg.depth_activation, o[:, 0:1]), scale_activation(cfg.scale_activation, o[:, 1:2])


def moments(samples, c: float = 2.0):
    """The predictive moments of docs/specification.md section 5 from per-pass (d, b) arrays, in f64:
    depth, epistemic (population variance), aleatoric (mean of c b^2), total."""
    d = np.stack([np.asarray(s[0], dtype=np.float64) for s in samples])
    b = np.stack([np.asarray(s[1], dtype=np.float64) for s in samples])
    depth = d.mean(0)
    epistemic = ((d - depth) ** 2).mean(0)
    aleatoric = (c * b * b).mean(0)
    return np.stack([depth, epistemic, aleatoric, epistemic + aleatoric])
