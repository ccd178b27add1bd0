"""The Python package against the CLI: the same runtime, so the same arrays bit for bit.

Needs the package installed (bash scripts/python.sh) and the CLI built (cargo build -p
bayesdepth-cli; BAYESDEPTH_CLI names another binary). GPU work runs on whatever adapter
wgpu finds (lavapipe without a GPU); with BAYESDEPTH_REQUIRE_GPU=1 a missing adapter fails
the tests instead of skipping them.
"""

from __future__ import annotations

import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import bayesdepth

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(os.environ.get("BAYESDEPTH_CLI", ROOT / "target" / "debug" / "bayesdepth"))
DEMO = ROOT / "models" / "demo_cenc.safetensors"
CDEC = ROOT / "models" / "cdec.safetensors"
PLANES = ("depth", "epistemic", "aleatoric", "total")


@pytest.fixture(scope="module")
def demo():
    """One predictor on the built-in demo model for the tests that only need some predictor."""
    try:
        p = bayesdepth.Predictor()
    except bayesdepth.DeviceError as e:
        if os.environ.get("BAYESDEPTH_REQUIRE_GPU") == "1":
            raise
        pytest.skip(f"no GPU adapter: {e}")
    with p:
        yield p


def photo(h: int, w: int, seed: int) -> np.ndarray:
    """A smooth image with edges and noise (not a model-size image: it is resized in)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w] / max(h, w)
    base = np.stack([np.sin(6 * x + seed), np.cos(5 * y), np.sin(4 * (x + y))], axis=-1)
    img = 127.5 * (1 + 0.8 * base) + rng.normal(0, 12, (h, w, 3))
    img[h // 3 : h // 2, w // 4 : w // 2] = (230, 40, 40)
    return np.clip(img, 0, 255).astype(np.uint8)


def cli_planes(tmp_path: Path, image: Path, passes: int, seed: int, models=()) -> dict[str, np.ndarray]:
    """The CLI's four npy planes for `image`."""
    assert CLI.exists(), f"{CLI} is missing: run `cargo build -p bayesdepth-cli` first"
    out = tmp_path / "cli"
    args = [str(CLI), "predict", str(image), "--passes", str(passes), "--seed", str(seed), "--out", str(out)]
    for m in models:
        args += ["--model", str(m)]
    subprocess.run(args, check=True, capture_output=True)
    return {k: np.load(out / f"{image.stem}_{k}.npy") for k in PLANES}


def assert_same(pred: bayesdepth.Prediction, ref: dict[str, np.ndarray]):
    for k in PLANES:
        got = getattr(pred, k)
        assert got.dtype == np.float32 and got.shape == ref[k].shape, (k, got.dtype, got.shape)
        assert np.array_equal(got, ref[k]), f"{k}: largest difference {np.abs(got - ref[k]).max()}"


def test_demo_model_equals_the_cli_bit_for_bit(demo, tmp_path):
    img = photo(70, 90, 0)
    path = tmp_path / "room.png"
    Image.fromarray(img).save(path)
    ref = cli_planes(tmp_path, path, passes=4, seed=3)
    from_array = demo.predict(img, passes=4, seed=3)
    assert from_array.samples == 4
    assert_same(from_array, ref)
    # A path decodes as the CLI decodes it; a strided view (a crop) reads as its elements.
    assert_same(demo.predict(path, passes=4, seed=3), ref)
    wide = np.zeros((70, 100, 3), np.uint8)
    wide[:, 5:95] = img
    assert_same(demo.predict(wide[:, 5:95], passes=4, seed=3), ref)
    # Another seed draws other masks.
    other = demo.predict(img, passes=4, seed=4)
    assert not np.array_equal(other.epistemic, ref["epistemic"])
    assert from_array.timings["seconds"] > 0 and from_array.timings["seconds_per_sample"] > 0


def test_ensemble_of_two_files_equals_the_cli(tmp_path):
    img = photo(48, 64, 1)
    path = tmp_path / "pair.png"
    Image.fromarray(img).save(path)
    ref = cli_planes(tmp_path, path, passes=1, seed=0, models=(DEMO, CDEC))
    with bayesdepth.Predictor([DEMO, str(CDEC)]) as p:
        pred = p.predict(img, passes=1, seed=0)
        assert p.info()["members"] == 2
    assert pred.samples == 2
    assert_same(pred, ref)
    # The same ensemble from bytes.
    with bayesdepth.Predictor([DEMO.read_bytes(), CDEC.read_bytes()]) as p:
        assert_same(p.predict(img, passes=1, seed=0), ref)


def test_bad_files_and_images_raise_clear_exceptions(demo, tmp_path):
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(DEMO.read_bytes()[:5000])
    with pytest.raises(bayesdepth.ModelError, match="truncated.safetensors"):
        bayesdepth.Predictor(truncated)
    with pytest.raises(bayesdepth.ModelError, match="not a valid safetensors"):
        bayesdepth.Model.inspect(b"\x00" * 16)
    with pytest.raises(OSError, match="missing.safetensors"):
        bayesdepth.Predictor(tmp_path / "missing.safetensors")
    with pytest.raises(TypeError, match="uint8.*float64"):
        demo.predict(np.zeros((32, 32, 3)))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        demo.predict(np.zeros((32, 32), np.uint8))
    with pytest.raises(TypeError, match="numpy array"):
        demo.predict([[1, 2, 3]])
    with pytest.raises(ValueError, match="passes"):
        demo.predict(np.zeros((32, 32, 3), np.uint8), passes=0)
    not_png = tmp_path / "notes.png"
    not_png.write_text("not an image")
    with pytest.raises(ValueError, match="notes.png"):
        demo.predict(not_png)
    with pytest.raises(ValueError, match="no variant"):
        bayesdepth.Predictor(dropout_sites="Middle")
    with pytest.raises(bayesdepth.DeviceError, match="no-such-adapter"):
        bayesdepth.Predictor(adapter="no-such-adapter")
    # The predictor still works after the errors.
    assert demo.predict(np.zeros((32, 32, 3), np.uint8), passes=2).samples == 2


def test_two_predictors_in_two_threads(tmp_path):
    imgs = {"cenc": photo(64, 80, 2), "cdec": photo(56, 72, 3)}
    preds = {"cenc": bayesdepth.Predictor(DEMO), "cdec": bayesdepth.Predictor(CDEC)}
    seeds = {"cenc": 5, "cdec": 6}
    want = {k: preds[k].predict(imgs[k], passes=4, seed=seeds[k]) for k in preds}
    got, errors = {k: [] for k in preds}, []

    def work(k):
        try:
            for _ in range(3):
                got[k].append(preds[k].predict(imgs[k], passes=4, seed=seeds[k]))
        except Exception as e:  # reported below, with the thread's name
            errors.append((k, e))

    threads = [threading.Thread(target=work, args=(k,)) for k in preds]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for k in preds:
        assert len(got[k]) == 3
        for g in got[k]:
            assert_same(g, {p: getattr(want[k], p) for p in PLANES})
    assert not np.array_equal(want["cenc"].depth[:56, :72], want["cdec"].depth)


def test_the_gil_is_released_while_the_gpu_works(demo):
    img = photo(96, 128, 4)
    span = {}

    def run():
        span["start"] = time.perf_counter()
        demo.predict(img, passes=48, seed=0)
        span["end"] = time.perf_counter()

    ticks = []
    t = threading.Thread(target=run)
    t.start()
    while t.is_alive():
        ticks.append(time.perf_counter())
    t.join()
    during = [x for x in ticks if span["start"] < x < span["end"]]
    seconds = span["end"] - span["start"]
    # With the GIL held for the whole call this thread could not tick at all inside it.
    assert seconds > 0.05, seconds
    assert len(during) > 1000, f"{len(during)} ticks of the other thread in {seconds:.2f} s"
    assert max(np.diff([span["start"], *during, span["end"]])) < 0.5 * seconds


def test_info_memory_and_inspect(demo):
    info = demo.info()
    assert info["adapter"] and info["members"] == 1 and info["batch"] >= 1
    assert info["dropout"]["variant"] == "CEnc" and info["dropout"]["sites"]
    assert info["profile"]["max_invocations"] >= 64
    mem = demo.memory()
    assert mem["total"] == sum(
        mem[k] for k in ("weights", "activations", "input_textures", "winograd", "accumulators", "staging", "uniforms")
    )
    assert mem["weights"] > 0
    meta = bayesdepth.Model.inspect(DEMO)
    assert meta == {**bayesdepth.Model.inspect(), "path": str(DEMO)}
    assert meta["encoder_widths"] == [16, 16, 32, 64, 96] and meta["members"] == 1
    assert meta["dropout"]["variant"] == "CEnc" and meta["height"] == 96 and meta["width"] == 128


def test_closed_predictor_refuses_work():
    p = bayesdepth.Predictor()
    with p:
        pass
    with pytest.raises(bayesdepth.BayesDepthError, match="closed"):
        p.predict(np.zeros((16, 16, 3), np.uint8))


def test_anytime_predictions_stop_in_whole_batches_and_equal_that_many_passes(demo):
    img = photo(60, 80, 5)
    # A huge tolerance stops at the first comparison (after two batches), a zero budget after
    # one batch: each equals a prediction of the passes it ran.
    two = demo.predict(img, passes=64, seed=3, until_converged=1e9)
    one = demo.predict(img, passes=64, seed=3, budget_ms=0)
    assert 0 < one.samples < two.samples < 64 and two.samples == 2 * one.samples
    for got in (one, two):
        want = demo.predict(img, passes=got.samples, seed=3)
        for k in PLANES:
            assert np.array_equal(getattr(got, k), getattr(want, k)), k
    with pytest.raises(ValueError, match="tolerance"):
        demo.predict(img, passes=8, until_converged=float("nan"))
    with pytest.raises(ValueError, match="budget_ms"):
        demo.predict(img, passes=8, budget_ms=-1)


def test_f16_weights_halve_the_memory_at_the_same_bits():
    img = photo(60, 80, 6)
    with bayesdepth.Predictor(weights="as-stored") as half, bayesdepth.Predictor(weights="f32") as full:
        a = half.predict(img, passes=4, seed=2)
        b = full.predict(img, passes=4, seed=2)
        for k in PLANES:
            assert np.array_equal(getattr(a, k), getattr(b, k)), k
        if half.info()["conv"]["reads"] == "Texture":
            assert half.memory()["weights"] < 0.6 * full.memory()["weights"]
    with pytest.raises(ValueError, match="as-stored"):
        bayesdepth.Predictor(weights="f8")


def test_eval_accumulators_merge_pickle_and_refuse_bad_input(tmp_path):
    import pickle

    data = bayesdepth.Dataset(ROOT / "tests" / "fixtures" / "dataset")
    assert len(data) == 6 and data.frames == sorted(data.frames)
    gt = data.depth(0)
    assert gt.dtype == np.float32 and gt.shape == data.rgb(0).shape[:2]
    pred, var = gt * 1.05 + 0.01, np.full_like(gt, 0.02)
    whole, a, b = (bayesdepth.EvalAccumulator() for _ in range(3))
    for acc in (whole, whole, a):
        acc.add(gt, pred, var)
    b.add(gt, pred, var)
    a.merge(pickle.loads(pickle.dumps(b)))
    assert a.images == 2 and a.finish() == whole.finish()
    assert bayesdepth.EvalAccumulator().finish() is None
    with pytest.raises(ValueError, match="marker"):
        bayesdepth.EvalAccumulator.from_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="differ in shape"):
        a.add(gt, pred[:, 1:], var)
    with pytest.raises(ValueError, match="range"):
        a.merge(bayesdepth.EvalAccumulator(0.5, 10.0))
    with pytest.raises(ValueError, match="min_depth < max_depth"):
        bayesdepth.EvalAccumulator(2.0, 1.0)
    with pytest.raises(IndexError, match="frame 6 of a dataset of 6"):
        data.rgb(6)


def test_a_streamed_ensemble_equals_the_resident_one(tmp_path):
    img = photo(48, 64, 2)
    with bayesdepth.Predictor([DEMO, CDEC]) as p:
        want = p.predict(img, passes=1, seed=0)
        resident_bytes = p.memory()["weights"]
    with bayesdepth.Predictor([DEMO, CDEC], resident=1) as p:
        assert p.info()["members"] == 2 and p.info()["resident_members"] == 1
        got = p.predict(img, passes=1, seed=0)
        assert 2 * p.memory()["weights"] == resident_bytes
    assert_same(got, {k: getattr(want, k) for k in PLANES})
    with pytest.raises(ValueError, match="resident"):
        bayesdepth.Predictor([DEMO, CDEC], resident=0)
