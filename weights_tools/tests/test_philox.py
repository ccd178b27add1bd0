import numpy as np
import pytest

from philox import drop_threshold, dropout_keep, keep_scale, philox4x32_10

# Random123's known answers, as quoted in docs/specification.md section 4.
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    (
        (0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344),
        (0xA4093822, 0x299F31D0),
        (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1),
    ),
]


@pytest.mark.parametrize("ctr,key,want", KAT)
def test_known_answers(ctr, key, want):
    got = tuple(int(w) for w in philox4x32_10(ctr, key))
    assert got == want


def test_vectorized_equals_scalar():
    idx = np.arange(100, dtype=np.uint64)
    vec = philox4x32_10((idx, 3, 9, 0), (123, 456))
    for i in (0, 17, 99):
        one = philox4x32_10((i, 3, 9, 0), (123, 456))
        assert all(int(v[i]) == int(o) for v, o in zip(vec, one))


@pytest.mark.parametrize("p", [0.3, 0.5])
def test_keep_rate_within_five_sigma(p):
    n = 1_000_000
    keep = dropout_keep((1, 1000, 1000), site=4, pass_index=2, seed=0x0123456789ABCDEF, p=p)
    q = 1 - p
    sigma = np.sqrt(n * q * (1 - q))
    assert abs(keep.sum() - n * q) < 5 * sigma


def test_channel_mode_shares_a_decision_per_channel():
    keep = dropout_keep((64, 3, 5), site=17, pass_index=0, seed=7, p=0.5, mode="channel")
    assert keep.shape == (64, 3, 5)
    per_channel = keep.reshape(64, -1)
    assert (per_channel == per_channel[:, :1]).all()
    assert 0 < per_channel[:, 0].sum() < 64


def test_threshold_and_scale():
    assert drop_threshold(0.5) == 1 << 31
    assert drop_threshold(0.0) == 0
    with pytest.raises(ValueError):
        drop_threshold(1.0)
    assert keep_scale(0.5) == np.float32(2.0)
