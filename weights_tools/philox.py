"""Philox4x32-10 in numpy and the dropout masks of docs/specification.md section 4.

The GPU draws every dropout mask from this generator, so a PyTorch pass that takes its masks
from `dropout_keep` uses exactly the decisions the WGSL kernels make:
key = (seed low 32 bits, seed high 32 bits); counter = (element, site, pass, 0), the element
being the flat NCHW index of the site's output (batch 1), or the channel in channel mode; an
element is dropped iff output word 0 < floor(p * 2^32).
"""

from __future__ import annotations

import numpy as np

_M0 = np.uint64(0xD2511F53)
_M1 = np.uint64(0xCD9E8D57)
_W0 = np.uint64(0x9E3779B9)
_W1 = np.uint64(0xBB67AE85)
_LO = np.uint64(0xFFFFFFFF)
_32 = np.uint64(32)


def philox4x32_10(counter, key):
    """Philox4x32-10 of counters `counter` (4 arrays or scalars of uint32) under `key` (2 uint32).

    Returns a tuple of 4 uint32 arrays.
    """
    c0, c1, c2, c3 = (np.asarray(c, dtype=np.uint64) for c in counter)
    c0, c1, c2, c3 = np.broadcast_arrays(c0, c1, c2, c3)
    k0, k1 = np.uint64(key[0]), np.uint64(key[1])
    for _ in range(10):
        p0 = _M0 * c0
        p1 = _M1 * c2
        hi0, lo0 = p0 >> _32, p0 & _LO
        hi1, lo1 = p1 >> _32, p1 & _LO
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
        k0 = (k0 + _W0) & _LO
        k1 = (k1 + _W1) & _LO
    return tuple(c.astype(np.uint32) for c in (c0, c1, c2, c3))


def seed_key(seed: int) -> tuple[int, int]:
    """The Philox key of a 64-bit seed."""
    return seed & 0xFFFFFFFF, (seed >> 32) & 0xFFFFFFFF


def drop_threshold(p: float) -> int:
    """floor(p * 2^32), with p rounded to f32 first as the Rust side stores it."""
    p32 = float(np.float32(p))
    if not 0.0 <= p32 < 1.0:
        raise ValueError(f"dropout probability must lie in [0, 1), got {p}")
    return int(np.floor(p32 * 4294967296.0))


def keep_scale(p: float) -> np.float32:
    """1 / (1 - p) in f64, rounded to f32 (p taken as f32), as the GPU multiplies kept values."""
    p32 = float(np.float32(p))
    return np.float32(1.0 / (1.0 - p32))


def dropout_keep(shape, site: int, pass_index: int, seed: int, p: float, mode: str = "element"):
    """Boolean keep mask of a site's output of `shape` (C, H, W) for one pass."""
    c, h, w = shape
    if mode == "element":
        n = c * h * w
    elif mode == "channel":
        n = c
    else:
        raise ValueError(f"dropout mode must be `element` or `channel`, got `{mode}`")
    idx = np.arange(n, dtype=np.uint64)
    word0 = philox4x32_10((idx, site, pass_index, 0), seed_key(seed))[0]
    keep = word0 >= np.uint32(drop_threshold(p))
    if mode == "element":
        return keep.reshape(c, h, w)
    return np.broadcast_to(keep.reshape(c, 1, 1), (c, h, w))
