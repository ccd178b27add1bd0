"""The CLI's point clouds as Open3D reads them: every valid pixel a point with the
input pixel's colour, back-projected with the default camera (60 degree horizontal field of
view), and --ply-keep q keeping the fraction q of the points with the lowest total variance.

Needs the CLI (BAYESDEPTH_CLI, default target/debug/bayesdepth; scripts/test.sh builds it
first) and Open3D (weights_tools/requirements.txt). GPU work runs on lavapipe without a GPU.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import open3d as o3d
from PIL import Image

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(os.environ.get("BAYESDEPTH_CLI", ROOT / "target" / "debug" / "bayesdepth"))


def predict(tmp: Path, image: Path, *extra: str) -> Path:
    assert CLI.exists(), f"{CLI} is missing: run `cargo build -p bayesdepth-cli` first"
    out = tmp / "out"
    subprocess.run([str(CLI), "predict", str(image), "--passes", "2", "--ply", "--out", str(out), *extra],
                   check=True, capture_output=True)
    return out


def test_open3d_reads_the_points_with_their_colours(tmp_path):
    h, w = 30, 40
    rgb = np.random.default_rng(3).integers(0, 256, (h, w, 3), dtype=np.uint8)
    image = tmp_path / "cloud.png"
    Image.fromarray(rgb).save(image)
    out = predict(tmp_path, image)
    cloud = o3d.io.read_point_cloud(str(out / "cloud.ply"))
    assert cloud.has_colors()
    points, colours = np.asarray(cloud.points), np.asarray(cloud.colors)
    depth = np.load(out / "cloud_depth.npy")
    assert np.all(depth > 0) and points.shape == (h * w, 3)
    # Pixel order, the pixel's own colour (Open3D scales uchar to [0, 1]).
    assert np.array_equal(np.round(colours * 255).astype(np.uint8), rgb.reshape(-1, 3))
    # z is the predicted depth; x, y the pinhole back-projection of the pixel centre.
    fx = (w / 2) / np.tan(np.radians(60.0) / 2)
    v, u = np.mgrid[0:h, 0:w]
    z = depth.astype(np.float64)
    want = np.stack([(u - (w / 2 - 0.5)) / fx * z, (v - (h / 2 - 0.5)) / fx * z, z], -1).reshape(-1, 3)
    # The CLI computes each point in f32 by the same three-operation formula on any CPU (no
    # sum to reorder), so a few f32 roundings, about 3e-7 of a value, are all it may differ by.
    assert np.allclose(points, want, rtol=1e-6, atol=1e-6)


def test_ply_keep_keeps_the_least_uncertain_points(tmp_path):
    h, w = 24, 32
    rgb = np.random.default_rng(4).integers(0, 256, (h, w, 3), dtype=np.uint8)
    image = tmp_path / "keep.png"
    Image.fromarray(rgb).save(image)
    out = predict(tmp_path, image, "--ply-keep", "0.3")
    cloud = o3d.io.read_point_cloud(str(out / "keep.ply"))
    total = np.load(out / "keep_total.npy").ravel()
    kept = round(0.3 * h * w)
    assert len(cloud.points) == kept
    # The kept pixels, in pixel order, are those of the lowest total variance.
    order = np.lexsort((np.arange(total.size), total))[:kept]
    pixels = np.sort(order)
    assert np.array_equal(np.round(np.asarray(cloud.colors) * 255).astype(np.uint8), rgb.reshape(-1, 3)[pixels])
    depth = np.load(out / "keep_depth.npy").ravel()
    assert np.allclose(np.asarray(cloud.points)[:, 2], depth[pixels], rtol=1e-6)
