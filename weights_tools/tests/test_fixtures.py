import filecmp
import os

import numpy as np

from make_fixtures import write_fixtures
from model import DEC_TINY, ENC_TINY

HERE = os.path.dirname(os.path.abspath(__file__))
COMMITTED = os.path.join(HERE, "..", "..", "tests", "fixtures")


def _generate(path):
    write_fixtures(str(path), "tiny", ENC_TINY, DEC_TINY, 64, 96, seed=3, with_moments=True)
    return sorted(os.listdir(path))


def test_make_fixtures_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    files = _generate(a)
    assert files == _generate(b)
    assert "tiny.safetensors" in files and "tiny_moments.npy" in files
    for f in files:
        assert filecmp.cmp(a / f, b / f, shallow=False), f"{f} differs between two runs"


def test_committed_fixtures_are_current(tmp_path):
    """The committed fixtures are what the script writes (to 1e-6: another torch build may
    round differently in the last bit)."""
    files = _generate(tmp_path)
    for f in files:
        if f.endswith(".npy"):
            fresh = np.load(tmp_path / f)
            committed = np.load(os.path.join(COMMITTED, f))
            assert fresh.dtype == committed.dtype and fresh.shape == committed.shape, f
            assert np.allclose(fresh, committed, rtol=1e-6, atol=1e-6), f"{f} is stale: rerun make_fixtures.py"
