"""The reference PyTorch model of docs/specification.md section 2: a ResNet18 encoder and a monodepth2-style
decoder with a (depth, log-scale) head, dropout at any subset of the sites of section 3.

Names follow torchvision inside `enc` (conv1, bn1, layer1.0.conv1, layer2.0.downsample.0, ...),
so ImageNet ResNet18 weights load from a local file with `load_imagenet_encoder` (nothing is
downloaded). The decoder is `dec.upconv{i}`, `dec.iconv{i}` (i = 4..0) and the heads
`dec.head{s}` (s = 0 full resolution, used by inference; 1..3 only for the multi-scale loss).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from philox import dropout_keep, keep_scale

ENC_PAPER = (64, 64, 128, 256, 512)
DEC_PAPER = (16, 32, 64, 128, 256)
ENC_TINY = (8, 8, 16, 32, 40)
DEC_TINY = (6, 8, 12, 24, 40)

#: Site names in id order (docs/specification.md section 3).
SITE_NAMES = (
    ["enc.conv1"]
    + [f"enc.layer{l}.{b}.conv{c}" for l in range(1, 5) for b in range(2) for c in (1, 2)]
    + [f"dec.{kind}{i}" for i in range(4, -1, -1) for kind in ("upconv", "iconv")]
)
assert len(SITE_NAMES) == 27

VARIANTS = {
    "none": [],
    "CEnc": list(range(0, 17)),
    "FEnc": [0],
    "LEnc": [16],
    "CDec": list(range(17, 27)),
    "FDec": [17, 18],
    "LDec": [26],
    "CEncCDec": list(range(0, 27)),
}


@dataclasses.dataclass
class Config:
    """Everything that fixes a model apart from its weights (the metadata of docs/specification.md section 6)."""

    enc: tuple = ENC_PAPER
    dec: tuple = DEC_PAPER
    height: int = 192
    width: int = 256
    mean: tuple = (0.45, 0.45, 0.45)
    std: tuple = (0.225, 0.225, 0.225)
    variant: str = "none"
    sites: tuple = ()
    p: float = 0.0
    mode: str = "element"
    depth_activation: str = "softplus"
    scale_activation: str = "exp"
    max_depth: float = 10.0

    @staticmethod
    def with_variant(variant: str, p: float, **kw) -> "Config":
        return Config(variant=variant, sites=tuple(VARIANTS[variant]), p=p, **kw)

    def metadata(self) -> dict:
        return {
            "format": 1,
            "arch": "resnet18-unet",
            "input": {"height": self.height, "width": self.width, "mean": list(self.mean), "std": list(self.std)},
            "dropout": {"variant": self.variant, "sites": list(self.sites), "p": self.p, "mode": self.mode},
            "heads": {"depth": self.depth_activation, "scale": self.scale_activation},
            "max_depth": self.max_depth,
        }

    @staticmethod
    def from_metadata(meta: dict, enc, dec) -> "Config":
        return Config(
            enc=tuple(enc),
            dec=tuple(dec),
            height=meta["input"]["height"],
            width=meta["input"]["width"],
            mean=tuple(meta["input"]["mean"]),
            std=tuple(meta["input"]["std"]),
            variant=meta["dropout"]["variant"],
            sites=tuple(meta["dropout"]["sites"]),
            p=meta["dropout"]["p"],
            mode=meta["dropout"]["mode"],
            depth_activation=meta["heads"]["depth"],
            scale_activation=meta["heads"]["scale"],
            max_depth=meta["max_depth"],
        )

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)


class Dropper:
    """Decides what each dropout site does in one forward pass.

    - `PhiloxDropper(seed, pass_index)`: the GPU's masks (docs/specification.md section 4), for references.
    - `TorchDropper()`: torch's own RNG (F.dropout / F.dropout2d), for training.
    - None: no dropout.
    """

    def __call__(self, x, site, p, mode):  # pragma: no cover - interface
        raise NotImplementedError


class PhiloxDropper(Dropper):
    def __init__(self, seed: int, pass_index: int):
        self.seed = seed
        self.pass_index = pass_index

    def __call__(self, x, site, p, mode):
        assert x.shape[0] == 1, "Philox masks are defined for batch 1"
        keep = dropout_keep(tuple(x.shape[1:]), site, self.pass_index, self.seed, p, mode)
        keep = torch.from_numpy(np.ascontiguousarray(keep)).to(x.device).unsqueeze(0)
        return torch.where(keep, x * torch.tensor(keep_scale(p), dtype=x.dtype), torch.zeros((), dtype=x.dtype))


class TorchDropper(Dropper):
    def __call__(self, x, site, p, mode):
        if mode == "channel":
            return F.dropout2d(x, p, training=True)
        return F.dropout(x, p, training=True)


class BasicBlock(nn.Module):
    def __init__(self, c_in, c_out, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))


class Encoder(nn.Module):
    """torchvision's ResNet18 feature extractor with the widths as parameters."""

    def __init__(self, widths):
        super().__init__()
        e = widths
        self.conv1 = nn.Conv2d(3, e[0], 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(e[0])
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = nn.Sequential(BasicBlock(e[0], e[1], 1), BasicBlock(e[1], e[1], 1))
        self.layer2 = nn.Sequential(BasicBlock(e[1], e[2], 2), BasicBlock(e[2], e[2], 1))
        self.layer3 = nn.Sequential(BasicBlock(e[2], e[3], 2), BasicBlock(e[3], e[3], 1))
        self.layer4 = nn.Sequential(BasicBlock(e[3], e[4], 2), BasicBlock(e[4], e[4], 1))


class Decoder(nn.Module):
    def __init__(self, enc, dec):
        super().__init__()
        for i in range(4, -1, -1):
            c_in = enc[4] if i == 4 else dec[i + 1]
            setattr(self, f"upconv{i}", nn.Conv2d(c_in, dec[i], 3, 1, 1, padding_mode="reflect"))
            c_cat = dec[i] + (enc[i - 1] if i > 0 else 0)
            setattr(self, f"iconv{i}", nn.Conv2d(c_cat, dec[i], 3, 1, 1, padding_mode="reflect"))
        for s in range(4):
            setattr(self, f"head{s}", nn.Conv2d(dec[s], 2, 3, 1, 1, padding_mode="reflect"))


def depth_activation(name: str, x):
    if name == "identity":
        return x
    if name == "softplus":
        return F.softplus(x)
    if name == "exp":
        return torch.exp(x)
    if name.startswith("sigmoid_range"):
        lo, hi = (float(v) for v in name[len("sigmoid_range(") : -1].split(","))
        return lo + (hi - lo) * torch.sigmoid(x)
    raise ValueError(f"unknown depth activation `{name}`")


def scale_activation(name: str, x):
    if name == "exp":
        return torch.exp(x)
    if name == "softplus":
        return F.softplus(x)
    raise ValueError(f"unknown scale activation `{name}`")


class DepthNet(nn.Module):
    """The resnet18-unet. forward(x, dropper) returns {scale s: (d, b)} at the input size."""

    def __init__(self, cfg: Config):
        super().__init__()
        self.cfg = cfg
        self.enc = Encoder(cfg.enc)
        self.dec = Decoder(cfg.enc, cfg.dec)

    def _drops(self, site, dropper):
        return dropper is not None and site in self.cfg.sites and self.cfg.p != 0.0

    def _site(self, x, site, dropper):
        if not self._drops(site, dropper):
            return x
        return dropper(x, site, self.cfg.p, self.cfg.mode)

    def _block(self, blk, name, x, site, dropper, tick):
        y = self._site(F.relu(blk.bn1(blk.conv1(x))), site, dropper)
        tick(f"{name}.conv1")
        short = x
        if blk.downsample is not None:
            short = blk.downsample(x)
            tick(f"{name}.downsample")
        z = blk.bn2(blk.conv2(y))
        return self._site(F.relu(z + short), site + 1, dropper)

    def features(self, x, dropper=None, tick=None):
        tick = tick or _no_tick
        e = self.enc
        f0 = F.relu(e.bn1(e.conv1(x)))
        tick("enc.conv1")
        if self._drops(0, dropper):
            # bayesdepth's dropout kernel of the stem's output (the end of the prefix).
            f0 = self._site(f0, 0, dropper)
            tick("dropout (site 0)")
        x = e.maxpool(f0)
        tick("enc.maxpool")
        feats = [f0]
        site = 1
        for number, layer in enumerate((e.layer1, e.layer2, e.layer3, e.layer4), 1):
            for b, blk in enumerate(layer):
                name = f"enc.layer{number}.{b}"
                x = self._block(blk, name, x, site, dropper, tick)
                tick(f"{name}.conv2")
                site += 2
            feats.append(x)
        return feats

    def forward(self, x, dropper=None, scales=(0,), tick=None):
        """With `tick`, tick(name) is called as each piece of the network is done, named as
        bayesdepth's `bench --profile` names the kernel that computes it (a conv with what
        its kernel fuses: its batch norm, activation, dropout and residual, the decoder's
        upsample and concatenation of its input; the head with its activations), for
        weights_tools/bench_torch.py --profile."""
        tick = tick or _no_tick
        feats = self.features(x, dropper, tick)
        x = feats[4]
        out = {}
        site = 17
        for i in range(4, -1, -1):
            x = self._site(F.elu(getattr(self.dec, f"upconv{i}")(x)), site, dropper)
            tick(f"dec.upconv{i}")
            x = F.interpolate(x, scale_factor=2, mode="nearest")
            if i > 0:
                x = torch.cat([x, feats[i - 1]], 1)
            x = self._site(F.elu(getattr(self.dec, f"iconv{i}")(x)), site + 1, dropper)
            tick(f"dec.iconv{i}")
            site += 2
            if i in scales:
                o = getattr(self.dec, f"head{i}")(x)
                d = depth_activation(self.cfg.depth_activation, o[:, 0:1])
                b = scale_activation(self.cfg.scale_activation, o[:, 1:2])
                out[i] = (d, b)
                tick(f"dec.head{i}")
        return out


def _no_tick(name):
    pass


def normalize(rgb_u8: np.ndarray, cfg: Config, height=None, width=None) -> torch.Tensor:
    """u8 H x W x 3 -> normalized 1 x 3 x h x w at the model's size (bilinear, half-pixel
    centres, no antialiasing, on the 0..255 values), as the preprocess kernel does."""
    h = height or cfg.height
    w = width or cfg.width
    x = torch.from_numpy(np.ascontiguousarray(rgb_u8)).permute(2, 0, 1).unsqueeze(0).float()
    if x.shape[2:] != (h, w):
        x = F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False, antialias=False)
    mean = torch.tensor(cfg.mean, dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.tensor(cfg.std, dtype=torch.float32).view(1, 3, 1, 1)
    return (x / 255.0 - mean) / std


def randomize_(model: DepthNet, seed: int, calibration_input: torch.Tensor | None = None):
    """Random but non-degenerate weights for tests: default init, then BatchNorm statistics
    measured on `calibration_input` (so activations keep their scale through the network) and
    perturbed, with random affine parameters, so that folding is exercised."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, nn.Conv2d):
                fan_in = m.in_channels * m.kernel_size[0] * m.kernel_size[1]
                bound = (3.0 / fan_in) ** 0.5
                m.weight.copy_((torch.rand(m.weight.shape, generator=g) * 2 - 1) * bound)
                if m.bias is not None:
                    m.bias.copy_((torch.rand(m.bias.shape, generator=g) * 2 - 1) * 0.1)
        for s in range(4):
            # Keep the heads' logits moderate so that exp/softplus outputs span a sane range
            # even under heavy decoder dropout.
            getattr(model.dec, f"head{s}").weight.mul_(0.25)
        if calibration_input is not None:
            for m in model.modules():
                if isinstance(m, nn.BatchNorm2d):
                    m.reset_running_stats()
                    m.momentum = None  # cumulative average over the calibration batch
            model.train()
            model.features(calibration_input)
            model.eval()
        for m in model.modules():
            if isinstance(m, nn.BatchNorm2d):
                n = m.num_features
                m.running_mean.add_((torch.rand(n, generator=g) * 2 - 1) * 0.1 * m.running_var.sqrt())
                m.running_var.mul_(0.75 + 0.5 * torch.rand(n, generator=g))
                m.weight.copy_(0.7 + 0.6 * torch.rand(n, generator=g))
                m.bias.copy_((torch.rand(n, generator=g) * 2 - 1) * 0.2)
                m.momentum = 0.1
    model.eval()
    return model


def load_imagenet_encoder(model: DepthNet, path: str):
    """Loads torchvision ResNet18 ImageNet weights from a local file into the encoder (the
    classifier `fc` is ignored). Only the paper's widths fit."""
    state = torch.load(path, map_location="cpu")
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    missing, unexpected = model.enc.load_state_dict(state, strict=False)
    missing = [k for k in missing if not k.endswith("num_batches_tracked")]
    if missing or unexpected:
        raise ValueError(f"not a ResNet18 state dict: missing {missing}, unexpected {unexpected}")
