import copy
import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.numpy import load_file

import export
import reference
from make_fixtures import synthetic_image
from model import DEC_TINY, ENC_TINY, VARIANTS, Config, DepthNet, PhiloxDropper, load_imagenet_encoder, normalize, randomize_


@pytest.fixture(scope="module")
def tiny():
    cfg = Config.with_variant("CEnc", 0.3, enc=ENC_TINY, dec=DEC_TINY, height=64, width=96)
    x = normalize(synthetic_image(64, 96, 1), cfg)
    model = randomize_(DepthNet(cfg), 1, calibration_input=x)
    return model, x


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("mode", ["element", "channel"])
def test_folded_model_matches_unfolded(tiny, tmp_path, variant, mode):
    model, x = tiny
    model = copy.deepcopy(model)
    model.cfg = dataclasses.replace(model.cfg, variant=variant, sites=tuple(VARIANTS[variant]), p=0.3, mode=mode)
    path = tmp_path / "m.safetensors"
    export.write(str(path), [model])
    tensors, cfg, members = reference.load(str(path))
    assert members == 1 and cfg.sites == model.cfg.sites and cfg.mode == mode
    dropper = PhiloxDropper(seed=99, pass_index=3)
    with torch.no_grad():
        d_ref, b_ref = model(x, dropper)[0]
        d, b = reference.forward(tensors[0], cfg, x, dropper)
    for name, got, want in (("d", d, d_ref), ("b", b, b_ref)):
        span = float(want.max() - want.min())
        err = float((got - want).abs().max())
        assert err < 1e-4 * span, f"{variant}/{mode} {name}: max abs diff {err} vs range {span}"


def test_export_roundtrip_is_identical(tiny, tmp_path):
    model, _ = tiny
    path = tmp_path / "m.safetensors"
    export.write(str(path), [model])
    folded = export.fold(model)
    loaded = load_file(str(path))
    assert sorted(loaded) == sorted(folded)
    for k, v in folded.items():
        assert loaded[k].dtype == np.float32
        assert np.array_equal(loaded[k], v), k
    with safe_open(str(path), "np") as f:
        meta = json.loads(f.metadata()["bayesdepth"])
    assert meta["format"] == 1 and meta["arch"] == "resnet18-unet"
    assert meta["dropout"]["sites"] == list(range(17))


def test_f16_export_within_f16_rounding(tiny, tmp_path):
    model, _ = tiny
    path = tmp_path / "m16.safetensors"
    export.write(str(path), [model], f16=True)
    folded = export.fold(model)
    loaded = load_file(str(path))
    for k, v in folded.items():
        assert loaded[k].dtype == np.float16
        got = loaded[k].astype(np.float32)
        # Round to nearest f16: relative error at most 2^-11 (normal range), absolute 2^-25 below.
        assert np.all(np.abs(got - v) <= np.maximum(np.abs(v) * 2.0**-11, 2.0**-24)), k


def test_ensemble_file_has_member_prefixes(tiny, tmp_path):
    model, _ = tiny
    other = randomize_(DepthNet(model.cfg), 2)
    path = tmp_path / "ens.safetensors"
    export.write(str(path), [model, other])
    tensors, cfg, members = reference.load(str(path))
    assert members == 2
    assert not torch.equal(tensors[0]["enc.conv1.weight"], tensors[1]["enc.conv1.weight"])
    assert sorted(tensors[0]) == sorted(export.fold(model))


def test_imagenet_names_load(tmp_path):
    """A state dict with torchvision's ResNet18 names (and its classifier) loads into the encoder."""
    cfg = Config()
    src = DepthNet(cfg).enc.state_dict()
    state = {k: torch.randn_like(v.float()).to(v.dtype) if v.is_floating_point() else v for k, v in src.items()}
    state["fc.weight"] = torch.zeros(1000, 512)
    state["fc.bias"] = torch.zeros(1000)
    assert "layer2.0.downsample.0.weight" in state and "layer4.1.bn2.running_var" in state
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    model = DepthNet(cfg)
    load_imagenet_encoder(model, str(path))
    assert torch.equal(model.enc.layer3[1].conv2.weight, state["layer3.1.conv2.weight"])
