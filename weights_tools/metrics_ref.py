"""An independent numpy implementation of the metrics of docs/specification.md section 7, written from the
definitions (not from the Rust code), and the fixture the Rust metrics are tested against.

    python weights_tools/metrics_ref.py --out tests/fixtures/metrics

Depth metrics per image over valid pixels (min_depth < gt < max_depth), predictions clamped
to [min_depth, max_depth], averaged over images. AUCE over the pooled valid pixels: for
alpha = 0.01..0.99 the share inside mean +- z sigma, z = Phi^-1(1 - alpha/2) (Python's
statistics.NormalDist), or inside the Laplace interval of the same variance, mean +- b ln(1/alpha)
with b = sigma / sqrt(2); AUCE = trapezoid of |coverage - (1 - alpha)|. AUSE: for f = 0.00..0.99
keep the int((1-f) N) pixels of lowest sigma (ties broken by lower error), RMSE of those,
oracle by lowest squared error, both divided by the full RMSE; AUSE = trapezoid of the gap.
Sigma and squared errors are rounded to f32 before sorting, as the Rust side stores them.
"""

from __future__ import annotations

import argparse
import json
import os
from statistics import NormalDist

import numpy as np

MIN_DEPTH, MAX_DEPTH = 1e-3, 10.0


def depth_metrics(gt, pred, lo=MIN_DEPTH, hi=MAX_DEPTH):
    gt = gt.astype(np.float64).ravel()
    pred = pred.astype(np.float64).ravel()
    valid = (gt > lo) & (gt < hi)
    if not valid.any():
        return None
    g, d = gt[valid], np.clip(pred[valid], lo, hi)
    ratio = np.maximum(g / d, d / g)
    return {
        "abs_rel": np.mean(np.abs(g - d) / g),
        "sq_rel": np.mean((g - d) ** 2 / g),
        "rmse": np.sqrt(np.mean((g - d) ** 2)),
        "rmse_log": np.sqrt(np.mean((np.log(g) - np.log(d)) ** 2)),
        "a1": np.mean(ratio < 1.25),
        "a2": np.mean(ratio < 1.25**2),
        "a3": np.mean(ratio < 1.25**3),
    }


def mean_depth_metrics(images):
    per = [m for m in (depth_metrics(g, p) for g, p, _ in images) if m is not None]
    return {k: float(np.mean([m[k] for m in per])) for k in per[0]}


def trapezoid(y, h):
    y = np.asarray(y, dtype=np.float64)
    return float(h * (y.sum() - 0.5 * (y[0] + y[-1])))


def uncertainty_metrics(images, lo=MIN_DEPTH, hi=MAX_DEPTH):
    g, d, v = (np.concatenate([np.asarray(im[k], dtype=np.float64).ravel() for im in images]) for k in range(3))
    valid = (g > lo) & (g < hi)
    g, d, v = g[valid], np.clip(d[valid], lo, hi), v[valid]
    sigma = np.sqrt(np.maximum(v, 0.0))
    err = np.abs(g - d)
    alphas = np.arange(1, 100) / 100.0
    nd = NormalDist()
    cov = np.array([np.mean(err <= nd.inv_cdf(1 - a / 2) * sigma) for a in alphas])
    cov_lap = np.array([np.mean(err <= np.log(1 / a) / np.sqrt(2) * sigma) for a in alphas])
    sig32 = sigma.astype(np.float32)
    e2 = (err * err).astype(np.float32).astype(np.float64)
    by_sigma = np.lexsort((e2, sig32))
    by_error = np.argsort(e2, kind="stable")
    n = len(e2)
    full = np.sqrt(e2.mean())
    fractions = np.arange(100) / 100.0

    def curve(order):
        out = []
        for f in fractions:
            k = int((1 - f) * n)
            out.append(np.sqrt(e2[order[:k]].mean()) / full if k > 0 else 0.0)
        return np.array(out)

    spars, oracle = curve(by_sigma), curve(by_error)
    return {
        "auce": trapezoid(np.abs(cov - (1 - alphas)), 0.01),
        "auce_laplace": trapezoid(np.abs(cov_lap - (1 - alphas)), 0.01),
        "ause_rmse": trapezoid(spars - oracle, 0.01),
        "coverage": cov.tolist(),
        "sparsification": spars.tolist(),
        "oracle": oracle.tolist(),
    }


def make_fixture(out: str, seed: int = 17):
    """Five images of random depth, predictions with errors of known spread, variances that
    partly track the error; one image with invalid pixels (0 and beyond the max)."""
    rng = np.random.default_rng(seed)
    os.makedirs(out, exist_ok=True)
    images = []
    for i in range(5):
        h, w = 12 + i, 17
        gt = rng.uniform(0.5, 9.0, (h, w)).astype(np.float32)
        sigma = rng.uniform(0.05, 0.6, (h, w))
        pred = (gt + rng.normal(0, 1, (h, w)) * sigma * rng.uniform(0.5, 1.5)).astype(np.float32)
        var = (sigma * rng.uniform(0.7, 1.3, (h, w))) ** 2
        if i == 3:
            gt[0, :5] = 0.0
            gt[1, :3] = 12.0
            pred[2, 0] = -1.0  # clamped to min_depth
        images.append((gt, pred, var.astype(np.float32)))
        np.save(os.path.join(out, f"img{i}_gt.npy"), gt)
        np.save(os.path.join(out, f"img{i}_mean.npy"), pred)
        np.save(os.path.join(out, f"img{i}_var.npy"), var.astype(np.float32))
    expected = {"images": 5, "depth": mean_depth_metrics(images), **uncertainty_metrics(images)}
    with open(os.path.join(out, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1, sort_keys=True)
        f.write("\n")


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "fixtures", "metrics"))
    make_fixture(ap.parse_args().out)


if __name__ == "__main__":
    main()
