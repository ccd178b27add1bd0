import torch

import bench_torch
from make_fixtures import synthetic_image
from model import DEC_TINY, ENC_TINY, Config, DepthNet, PhiloxDropper, normalize, randomize_


def test_ticks_name_every_piece_once_and_leave_the_output_unchanged():
    cfg = Config.with_variant("CEncCDec", 0.3, enc=ENC_TINY, dec=DEC_TINY, height=64, width=96)
    x = normalize(synthetic_image(64, 96, 1), cfg)
    model = randomize_(DepthNet(cfg), 1, calibration_input=x)
    names = []
    with torch.no_grad():
        plain = model(x, PhiloxDropper(seed=5, pass_index=2))[0]
        ticked = model(x, PhiloxDropper(seed=5, pass_index=2), tick=names.append)[0]
    for got, want in zip(ticked, plain):
        assert torch.equal(got, want)
    blocks = []
    for layer in range(1, 5):
        for b in range(2):
            name = f"enc.layer{layer}.{b}"
            down = [f"{name}.downsample"] if getattr(model.enc, f"layer{layer}")[b].downsample else []
            blocks += [f"{name}.conv1", *down, f"{name}.conv2"]
    decoder = [f"dec.{conv}{i}" for i in range(4, -1, -1) for conv in ("upconv", "iconv")]
    assert names == ["enc.conv1", "dropout (site 0)", "enc.maxpool", *blocks, *decoder, "dec.head0"]
    # The paper's widths have a shortcut conv in layers 2-4 only; so have these.
    assert sum(n.endswith("downsample") for n in names) == 3
    # Without dropout at site 0 there is no dropout kernel, and no such piece.
    names.clear()
    with torch.no_grad():
        model(x, None, tick=names.append)
    assert "dropout (site 0)" not in names and names[:2] == ["enc.conv1", "enc.maxpool"]


def test_pieces_keep_each_names_fastest_time(monkeypatch):
    clock = iter([1.0, 1.5, 10.2, 10.9, 20.3, 22.0])
    monkeypatch.setattr(bench_torch.time, "perf_counter", lambda: next(clock))
    pieces = bench_torch.Pieces()
    for start in (0.0, 10.0, 20.0):
        tick = pieces.start(start)
        tick("a")
        tick("b")
    # a: 1.0, 0.2, 0.3; b: 0.5, 0.7, 1.7
    assert abs(pieces.fastest["a"] - 0.2) < 1e-9 and abs(pieces.fastest["b"] - 0.5) < 1e-9
    assert list(pieces.fastest) == ["a", "b"]
