"""Open3D's ICP on fixed clouds: the committed fixture the Rust ICP is checked against.

    python3 -m venv /tmp/o3d && /tmp/o3d/bin/pip install -r weights_tools/requirements-icp.txt
    /tmp/o3d/bin/python weights_tools/icp_ref.py --out tests/fixtures/icp

The clouds sample a small room corner (floor, two walls, a box) with noise; the source is
the same scene seen after a known small motion, sampled independently. Open3D runs
registration_icp from the identity with max_correspondence_distance 0.2 and its default
convergence criteria, point-to-point and point-to-plane (target normals from
estimate_normals with 30 nearest neighbours). Writes source.npy, target.npy (N x 3, f64) and
expected.json (the transformations, fitness, inlier RMSE, the motion used).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
import open3d as o3d

MAX_DIST = 0.2


def scene_points(rng, n):
    """n points on a floor (y = 0), walls x = 0 and z = 3, and a box, metres."""
    kinds = rng.choice(4, n, p=[0.35, 0.25, 0.25, 0.15])
    p = np.zeros((n, 3))
    u, v = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    f = kinds == 0
    p[f] = np.stack([u[f] * 3, np.zeros(f.sum()), v[f] * 3], 1)
    f = kinds == 1
    p[f] = np.stack([np.zeros(f.sum()), u[f] * 2.5, v[f] * 3], 1)
    f = kinds == 2
    p[f] = np.stack([u[f] * 3, v[f] * 2.5, np.full(f.sum(), 3.0)], 1)
    f = kinds == 3  # top and front of a box [1, 1.8] x [0, 0.7] x [1.2, 2]
    top = rng.random(n) < 0.5
    g = f & top
    p[g] = np.stack([1 + 0.8 * u[g], np.full(g.sum(), 0.7), 1.2 + 0.8 * v[g]], 1)
    g = f & ~top
    p[g] = np.stack([1 + 0.8 * u[g], 0.7 * v[g], np.full(g.sum(), 1.2)], 1)
    return p + rng.normal(0, 0.003, p.shape)


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "fixtures", "icp"))
    args = ap.parse_args()
    rng = np.random.default_rng(23)
    target = scene_points(rng, 3000)
    motion = np.eye(4)
    motion[:3, :3] = rotation([0.2, 1.0, 0.1], np.radians(3.0))
    motion[:3, 3] = [0.05, -0.02, 0.04]
    # source = the scene in a frame moved by `motion`: p_source = motion^-1 p_world.
    inv = np.linalg.inv(motion)
    world = scene_points(rng, 2500)
    source = world @ inv[:3, :3].T + inv[:3, 3]
    os.makedirs(args.out, exist_ok=True)
    np.save(os.path.join(args.out, "source.npy"), source)
    np.save(os.path.join(args.out, "target.npy"), target)
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(source))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target))
    tgt.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(30))
    reg = o3d.pipelines.registration
    out = {"open3d": o3d.__version__, "max_correspondence_distance": MAX_DIST, "motion": motion.tolist()}
    for name, est in (("point_to_point", reg.TransformationEstimationPointToPoint()), ("point_to_plane", reg.TransformationEstimationPointToPlane())):
        r = reg.registration_icp(src, tgt, MAX_DIST, np.eye(4), est, reg.ICPConvergenceCriteria())
        out[name] = {"transformation": np.asarray(r.transformation).tolist(), "fitness": r.fitness, "inlier_rmse": r.inlier_rmse}
    with open(os.path.join(args.out, "expected.json"), "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
