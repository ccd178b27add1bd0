import filecmp
import json
import os

import numpy as np
from safetensors.numpy import load_file

from make_fixtures import write_fixtures
from model import DEC_TINY, ENC_TINY

HERE = os.path.dirname(os.path.abspath(__file__))
COMMITTED = os.path.join(HERE, "..", "..", "tests", "fixtures")

# PyTorch's CPU kernels sum in another order on another instruction set (AVX2 against
# AVX-512, say), so a fixture written on one CPU differs from a fresh one on another by float32
# rounding carried through the network: up to 4.3e-6 of a plane's range (tiny_cdec_b.npy)
# between the committed files, written on a Xeon (AVX-512), and a fresh run on an AMD EPYC
# (AVX2). A stale fixture (another seed, width or p) differs by a large part of the range.
REORDERING_TOL = 1e-5


def _generate(path, seed=3):
    write_fixtures(str(path), "tiny", ENC_TINY, DEC_TINY, 64, 96, seed=seed, with_moments=True)
    return sorted(os.listdir(path))


def _planes(a):
    """The planes whose ranges set the tolerance: each channel of a C x H x W array (the
    moments' depth, epistemic, aleatoric and total differ in scale by orders of magnitude),
    else the whole array."""
    return list(a) if a.ndim == 3 else [a]


def _float_mismatch(name, fresh, committed):
    """None where `fresh` matches `committed` to float reordering, else the largest
    difference relative to its plane's range. A NaN or infinity on one side only, or a
    constant plane that changed, counts as an infinite difference."""
    worst = 0.0
    for f, c in zip(_planes(fresh.astype(np.float64)), _planes(committed.astype(np.float64))):
        if not np.array_equal(np.isnan(f), np.isnan(c)):
            return np.inf
        finite = np.isfinite(c)
        if not np.array_equal(f[~finite], c[~finite], equal_nan=True) or not np.isfinite(f[finite]).all():
            return np.inf
        if not finite.any():
            continue
        span = float(c[finite].max() - c[finite].min())
        err = float(np.abs(f[finite] - c[finite]).max())
        rel = err / span if span > 0 else (0.0 if err == 0 else np.inf)
        worst = max(worst, rel)
    return worst


def compare_fixtures(fresh_dir, committed_dir):
    """What differs between a freshly written fixture folder and the committed one:
    (problems, reordered). `problems` names every file that is stale; `reordered` every
    float file that differs only as float reordering explains, with its relative difference."""
    problems, reordered = [], []
    fresh_files = sorted(os.listdir(fresh_dir))
    for f in fresh_files:
        committed_path = os.path.join(committed_dir, f)
        fresh_path = os.path.join(fresh_dir, f)
        if not os.path.exists(committed_path):
            problems.append(f"{f}: not committed")
        elif f.endswith(".npy"):
            fresh, committed = np.load(fresh_path), np.load(committed_path)
            if fresh.dtype != committed.dtype or fresh.shape != committed.shape:
                problems.append(f"{f}: {fresh.dtype}{list(fresh.shape)} against committed {committed.dtype}{list(committed.shape)}")
            elif not np.issubdtype(fresh.dtype, np.floating):
                if not np.array_equal(fresh, committed):
                    problems.append(f"{f}: {int((fresh != committed).sum())} integer values differ")
            else:
                rel = _float_mismatch(f, fresh, committed)
                if rel > REORDERING_TOL:
                    problems.append(f"{f}: differs by {rel:.3g} of a plane's range (float reordering explains {REORDERING_TOL:g})")
                elif rel > 0:
                    reordered.append((f, rel))
        elif f.endswith(".safetensors"):
            # BatchNorm statistics are measured on the input by the network, so the folded
            # weights reorder like the outputs; names, shapes, dtypes and metadata must be equal.
            fresh, committed = load_file(fresh_path), load_file(committed_path)
            if sorted(fresh) != sorted(committed):
                problems.append(f"{f}: tensor names differ")
                continue
            worst = 0.0
            for k in sorted(fresh):
                a, b = fresh[k], committed[k]
                if a.dtype != b.dtype or a.shape != b.shape:
                    problems.append(f"{f}: {k}: {a.dtype}{list(a.shape)} against committed {b.dtype}{list(b.shape)}")
                    continue
                rel = _float_mismatch(k, a.reshape(1, -1), b.reshape(1, -1))
                if rel > REORDERING_TOL:
                    problems.append(f"{f}: {k} differs by {rel:.3g} of its range")
                elif rel > 0:
                    worst = max(worst, rel)
            if worst > 0:
                reordered.append((f, worst))
            if _metadata(fresh_path) != _metadata(committed_path):
                problems.append(f"{f}: metadata differs")
        elif not filecmp.cmp(fresh_path, committed_path, shallow=False):
            problems.append(f"{f}: differs")
    return problems, reordered


def _metadata(path):
    with open(path, "rb") as fh:
        n = int.from_bytes(fh.read(8), "little")
        return json.loads(fh.read(n)).get("__metadata__")


def test_make_fixtures_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    files = _generate(a)
    assert files == _generate(b)
    assert "tiny.safetensors" in files and "tiny_moments.npy" in files
    for f in files:
        assert filecmp.cmp(a / f, b / f, shallow=False), f"{f} differs between two runs"


def test_committed_fixtures_are_current(tmp_path):
    """The committed fixtures are what the script writes, up to the float reordering of
    another CPU's PyTorch kernels."""
    _generate(tmp_path)
    problems, reordered = compare_fixtures(tmp_path, COMMITTED)
    for f, rel in reordered:
        print(f"{f}: differs by {rel:.3g} of its range, as float reordering on this CPU explains")
    assert not problems, "stale fixtures (rerun make_fixtures.py):\n" + "\n".join(problems)


def test_a_stale_fixture_fails_and_reordering_passes(tmp_path):
    """The check rejects a fixture written with another seed, and accepts the committed one
    with float32 rounding noise of 1e-6 of each plane's range added."""
    stale = tmp_path / "stale"
    _generate(stale, seed=4)
    problems, _ = compare_fixtures(stale, COMMITTED)
    assert any(p.startswith("tiny_cenc_d.npy: differs by") for p in problems), problems
    assert any(p.startswith("tiny_input_rgb.npy") for p in problems), problems

    noisy = tmp_path / "noisy"
    noisy.mkdir()
    rng = np.random.default_rng(0)
    for f in os.listdir(COMMITTED):
        if not f.endswith(".npy"):
            continue
        a = np.load(os.path.join(COMMITTED, f))
        if np.issubdtype(a.dtype, np.floating):
            planes = _planes(a.astype(np.float64))
            a = np.stack([p + 1e-6 * (p.max() - p.min()) * rng.uniform(-1, 1, p.shape) for p in planes])
            a = a.reshape(np.load(os.path.join(COMMITTED, f)).shape).astype(np.float32)
        np.save(noisy / f, a)
    problems, reordered = compare_fixtures(noisy, COMMITTED)
    assert not problems, problems
    assert any(f == "tiny_moments.npy" for f, _ in reordered), reordered

    # A NaN is no reordering, whatever the tolerance.
    a = np.load(noisy / "tiny_off_d.npy")
    a[3, 4] = np.nan
    np.save(noisy / "tiny_off_d.npy", a)
    problems, _ = compare_fixtures(noisy, COMMITTED)
    assert problems == ["tiny_off_d.npy: differs by inf of a plane's range (float reordering explains 1e-05)"], problems
