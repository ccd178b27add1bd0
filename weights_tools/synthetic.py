"""Procedural indoor RGB-D scenes in the spirit of SceneNet RGB-D, written in the dataset
layout of docs/specification.md section 9. Deterministic by seed; train and test splits use disjoint scene
seeds.

    python weights_tools/synthetic.py --out data/synth-train --split train
    python weights_tools/synthetic.py --out data/synth-test --split test
    python weights_tools/synthetic.py --out data/synth-ood --split ood

A scene is a room of random size (textured walls, floor and ceiling) with furniture-like
boxes (rotated about the vertical axis) and spheres, each with its own procedural texture
(checker, stripes, tiles, wood grain, smooth noise, plain), lit by a point light with
Lambertian shading and hard shadows, plus ambient light. A short camera trajectory moves
through the room; every frame is rendered by ray casting, one ray per pixel centre for colour
and z-depth alike. Consecutive frames of a trajectory form the ICP pairs.

The `ood` split tests the paper's Fig. 3 claim (epistemic uncertainty rises on what training
never showed): rooms like the test split's, each frame rendered twice, `with/` holding one or
two unfamiliar objects in view and `without/` the same frame without them (the same camera,
lights and sensor noise). The objects are upright capped cylinders (training has only boxes
and spheres) textured with polka dots (no training texture has dots); with/mask/NNNNNN.png is
255 on their pixels. Both folders have the dataset layout below.

Files: intrinsics.json, rgb/NNNNNN.png (8-bit RGB), depth/NNNNNN.png (16-bit, millimetres),
poses.txt ("index tx ty tz qx qy qz qw", camera-to-world, OpenCV camera axes: x right, y
down, z forward; world y up), pairs.txt ("i j"), scenes.txt ("index scene_seed").
"""

from __future__ import annotations

import argparse
import functools
import json
import multiprocessing
import os

import numpy as np
from PIL import Image

WIDTH, HEIGHT = 160, 120
FOV_X_DEG = 60.0
# first seed, scenes, frames per scene. Many rooms with few frames each: 120 rooms of 16 frames
# (the first models' data, still `--scenes 120 --frames 16`) let a network learn the rooms.
SPLITS = {"train": (0, 1500, 4), "test": (100_000, 30, 8), "ood": (200_000, 30, 3)}


def intrinsics(w=WIDTH, h=HEIGHT, fov_x=FOV_X_DEG):
    fx = (w / 2) / np.tan(np.radians(fov_x) / 2)
    return {"fx": fx, "fy": fx, "cx": w / 2 - 0.5, "cy": h / 2 - 0.5, "width": w, "height": h, "depth": "z"}


# ---------------------------------------------------------------------------- textures
def texture(kind, params, u, v):
    """RGB in [0, 1] for surface coordinates u, v (metres)."""
    c1, c2, s, ang, ph = params["c1"], params["c2"], params["scale"], params["angle"], params["phase"]
    ru = u * np.cos(ang) - v * np.sin(ang)
    rv = u * np.sin(ang) + v * np.cos(ang)
    if kind == "checker":
        t = ((np.floor(ru / s) + np.floor(rv / s)) % 2)[..., None]
    elif kind == "stripes":
        t = (0.5 + 0.5 * np.sin(2 * np.pi * ru / s + ph))[..., None]
    elif kind == "tiles":
        fu, fv = (ru / s) % 1.0, (rv / s) % 1.0
        t = ((fu < 0.06) | (fv < 0.06)).astype(np.float64)[..., None]
    elif kind == "wood":
        r = np.sqrt((ru * 3) ** 2 + (0.3 * rv) ** 2) + 0.3 * np.sin(rv * 4 + ph)
        t = (0.5 + 0.5 * np.sin(2 * np.pi * r / s))[..., None] ** 2
    elif kind == "noise":
        f = params["freqs"]
        t = sum(np.sin(fx * ru + fy * rv + p) for fx, fy, p in f) / len(f)
        t = (0.5 + 0.5 * t)[..., None]
    elif kind == "dots":  # the out-of-distribution family: never drawn by random_material
        fu, fv = (ru / s) % 1.0 - 0.5, (rv / s) % 1.0 - 0.5
        t = ((fu * fu + fv * fv) < 0.09).astype(np.float64)[..., None]
    else:  # plain with slight variation
        t = (0.5 + 0.1 * np.sin(ru * 7 + ph) * np.sin(rv * 5))[..., None]
    return c1 * (1 - t) + c2 * t


def random_material(rng):
    kind = rng.choice(["checker", "stripes", "tiles", "wood", "noise", "plain"])
    base = rng.uniform(0.15, 0.9, 3)
    other = np.clip(base * rng.uniform(0.4, 1.3) + rng.normal(0, 0.15, 3), 0.05, 1.0)
    return {
        "kind": kind,
        "c1": base,
        "c2": other,
        "scale": rng.uniform(0.08, 0.6),
        "angle": rng.uniform(0, np.pi),
        "phase": rng.uniform(0, 2 * np.pi),
        "freqs": [(rng.uniform(-12, 12), rng.uniform(-12, 12), rng.uniform(0, 6.3)) for _ in range(4)],
    }


# ---------------------------------------------------------------------------- scene
def unfamiliar_material(rng):
    """Polka dots in two saturated, opposed colours: a texture family absent from training."""
    hue = rng.uniform(0, 1)
    c1 = np.array([0.5 + 0.45 * np.cos(2 * np.pi * (hue + k / 3)) for k in range(3)])
    return {"kind": "dots", "c1": c1, "c2": 1.0 - c1, "scale": rng.uniform(0.08, 0.2),
            "angle": rng.uniform(0, np.pi), "phase": 0.0, "freqs": []}


class Scene:
    def __init__(self, seed: int):
        rng = np.random.default_rng(seed)
        self.rng = rng
        self.size = np.array([rng.uniform(3.0, 6.0), rng.uniform(2.4, 3.2), rng.uniform(3.5, 7.0)])
        self.room_mats = [random_material(rng) for _ in range(6)]  # -x, +x, floor, ceiling, -z, +z
        self.boxes = []
        for _ in range(rng.integers(3, 9)):
            half = np.array([rng.uniform(0.15, 0.8), rng.uniform(0.15, 1.0), rng.uniform(0.15, 0.8)])
            centre = np.array([rng.uniform(half[0], self.size[0] - half[0]), half[1], rng.uniform(half[2], self.size[2] - half[2])])
            self.boxes.append({"c": centre, "h": half, "theta": rng.uniform(0, np.pi), "mat": random_material(rng)})
        self.spheres = []
        for _ in range(rng.integers(0, 4)):
            r = rng.uniform(0.1, 0.45)
            if self.boxes and rng.random() < 0.5:
                b = self.boxes[rng.integers(len(self.boxes))]
                c = b["c"] + np.array([0, b["h"][1] + r, 0])
            else:
                c = np.array([rng.uniform(r, self.size[0] - r), r, rng.uniform(r, self.size[2] - r)])
            self.spheres.append({"c": c, "r": r, "mat": random_material(rng)})
        # Unfamiliar objects (the ood split only): upright capped cylinders.
        self.cylinders = []
        self.light = np.array([rng.uniform(0.3, 0.7) * self.size[0], self.size[1] - 0.2, rng.uniform(0.3, 0.7) * self.size[2]])
        self.light_power = rng.uniform(5.0, 12.0)
        self.ambient = rng.uniform(0.15, 0.35)

    def inside_furniture(self, p, margin=0.25):
        for b in self.boxes:
            q = _to_box(p[None], b)[0]
            if np.all(np.abs(q) < b["h"] + margin):
                return True
        if any(np.linalg.norm(p - s["c"]) < s["r"] + margin for s in self.spheres):
            return True
        return any(np.hypot(*(p - c["c"])[[0, 2]]) < c["r"] + margin and p[1] < c["height"] + margin for c in self.cylinders)


def _rot_y(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _to_box(p, b):
    return (p - b["c"]) @ _rot_y(b["theta"])  # rows: R^T (p - c)


def intersect(scene: Scene, o, d, objects_only=False):
    """Nearest hit along rays o + t d (o: (3,) or (N,3), d: (N,3)). Returns t, normal, id, u, v."""
    n = d.shape[0]
    o = np.broadcast_to(o, d.shape)
    t_best = np.full(n, np.inf)
    normal = np.zeros((n, 3))
    obj = np.full(n, -1)
    uv = np.zeros((n, 2))
    eps = 1e-6
    if not objects_only:
        size = scene.size
        for axis in range(3):
            with np.errstate(divide="ignore", invalid="ignore"):
                t_lo = (0.0 - o[:, axis]) / d[:, axis]
                t_hi = (size[axis] - o[:, axis]) / d[:, axis]
            for side, t in ((0, t_lo), (1, t_hi)):
                ok = (t > eps) & (t < t_best)
                p = o + t[:, None] * d
                others = [a for a in range(3) if a != axis]
                inside = np.all((p[:, others] >= -1e-6) & (p[:, others] <= size[others] + 1e-6), axis=1)
                hit = ok & inside
                t_best = np.where(hit, t, t_best)
                nrm = np.zeros(3)
                nrm[axis] = 1.0 if side == 0 else -1.0
                normal[hit] = nrm
                obj[hit] = {0: 0, 1: 2, 2: 4}[axis] + side
                uv[hit] = p[hit][:, others]
    for i, b in enumerate(scene.boxes):
        R = _rot_y(b["theta"])
        lo_o = (o - b["c"]) @ R
        ld = d @ R
        ld = np.where(np.abs(ld) < 1e-12, 1e-12, ld)  # no 0/0: slabs parallel to a ray
        t1 = (-b["h"] - lo_o) / ld
        t2 = (b["h"] - lo_o) / ld
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
        t_near = tmin.max(axis=1)
        t_far = tmax.min(axis=1)
        hit = (t_near < t_far) & (t_near > eps) & (t_near < t_best)
        if not hit.any():
            continue
        axis = tmin.argmax(axis=1)
        t_best = np.where(hit, t_near, t_best)
        ln = np.zeros((n, 3))
        ln[np.arange(n), axis] = -np.sign(ld[np.arange(n), axis])
        normal[hit] = (ln @ R.T)[hit]
        obj[hit] = 6 + i
        lp = lo_o + t_near[:, None] * ld
        u_ax = np.where(axis == 0, 2, 0)
        v_ax = np.where(axis == 1, 2, 1)
        uv[hit, 0] = lp[np.arange(n), u_ax][hit]
        uv[hit, 1] = lp[np.arange(n), v_ax][hit]
    for i, s in enumerate(scene.spheres):
        oc = o - s["c"]
        bq = np.einsum("ij,ij->i", oc, d)
        cq = np.einsum("ij,ij->i", oc, oc) - s["r"] ** 2
        aq = np.einsum("ij,ij->i", d, d)
        disc = bq * bq - aq * cq
        with np.errstate(invalid="ignore"):
            t = (-bq - np.sqrt(disc)) / aq
        hit = (disc > 0) & (t > eps) & (t < t_best)
        if not hit.any():
            continue
        t_best = np.where(hit, t, t_best)
        p = o + t[:, None] * d
        nrm = (p - s["c"]) / s["r"]
        normal[hit] = nrm[hit]
        obj[hit] = 6 + len(scene.boxes) + i
        uv[hit, 0] = (np.arctan2(nrm[hit, 2], nrm[hit, 0]) * s["r"])
        uv[hit, 1] = (np.arcsin(np.clip(nrm[hit, 1], -1, 1)) * s["r"])
    first_cylinder = 6 + len(scene.boxes) + len(scene.spheres)
    for i, c in enumerate(scene.cylinders):
        # Side: |(o + t d - c)_xz| = r with 0 <= y <= height; cap: y = height within r.
        oc = o - c["c"]
        a = d[:, 0] ** 2 + d[:, 2] ** 2
        b = oc[:, 0] * d[:, 0] + oc[:, 2] * d[:, 2]
        q = oc[:, 0] ** 2 + oc[:, 2] ** 2 - c["r"] ** 2
        disc = b * b - a * q
        with np.errstate(invalid="ignore", divide="ignore"):
            t_side = (-b - np.sqrt(disc)) / a
        y = oc[:, 1] + t_side * d[:, 1]
        side = (disc > 0) & (a > 1e-12) & (t_side > eps) & (y >= 0) & (y <= c["height"])
        with np.errstate(invalid="ignore", divide="ignore"):
            t_cap = (c["height"] - oc[:, 1]) / d[:, 1]
        pc = oc + t_cap[:, None] * d
        cap = (np.abs(d[:, 1]) > 1e-12) & (t_cap > eps) & (pc[:, 0] ** 2 + pc[:, 2] ** 2 <= c["r"] ** 2)
        t_c = np.where(side & (~cap | (t_side < t_cap)), t_side, np.where(cap, t_cap, np.inf))
        hit = np.isfinite(t_c) & (t_c < t_best)
        if not hit.any():
            continue
        t_best = np.where(hit, t_c, t_best)
        p = oc + t_c[:, None] * d
        on_cap = hit & cap & (t_c == t_cap)
        nrm = np.stack([p[:, 0] / c["r"], np.zeros(n), p[:, 2] / c["r"]], axis=1)
        nrm[on_cap] = [0.0, 1.0, 0.0]
        normal[hit] = nrm[hit]
        obj[hit] = first_cylinder + i
        uv[hit, 0] = np.where(on_cap, p[:, 0], np.arctan2(p[:, 2], p[:, 0]) * c["r"])[hit]
        uv[hit, 1] = np.where(on_cap, p[:, 2], p[:, 1])[hit]
    return t_best, normal, obj, uv


def shade(scene: Scene, o, d):
    """Colour and ray parameter t of the first hit of each ray."""
    t, normal, obj, uv = intersect(scene, o, d)
    p = np.broadcast_to(o, d.shape) + t[:, None] * d
    mats = scene.room_mats + [b["mat"] for b in scene.boxes] + [s["mat"] for s in scene.spheres]
    mats += [c["mat"] for c in scene.cylinders]
    albedo = np.zeros((d.shape[0], 3))
    for i, m in enumerate(mats):
        sel = obj == i
        if sel.any():
            albedo[sel] = texture(m["kind"], m, uv[sel, 0], uv[sel, 1])
    to_light = scene.light - p
    dist = np.linalg.norm(to_light, axis=1)
    ldir = to_light / dist[:, None]
    # Normals face the camera.
    flip = np.einsum("ij,ij->i", normal, d) > 0
    normal[flip] *= -1
    lambert = np.clip(np.einsum("ij,ij->i", normal, ldir), 0, None)
    ts, _, _, _ = intersect(scene, p + 1e-3 * normal, ldir, objects_only=True)
    lit = ts > dist
    irr = scene.light_power * lambert * lit / (1.0 + dist * dist)
    color = albedo * (scene.ambient + irr[:, None])
    unfamiliar = obj >= 6 + len(scene.boxes) + len(scene.spheres)
    return color, t, unfamiliar


def camera_rays(R, w, h, K, supersample=1):
    s = supersample
    ys, xs = np.mgrid[0:h * s, 0:w * s].astype(np.float64)
    x = (xs + 0.5) / s - 0.5
    y = (ys + 0.5) / s - 0.5
    dirs_cam = np.stack([(x - K["cx"]) / K["fx"], (y - K["cy"]) / K["fy"], np.ones_like(x)], -1).reshape(-1, 3)
    return dirs_cam @ R.T, dirs_cam


def look_rotation(forward):
    """Camera-to-world rotation for OpenCV axes (x right, y down, z forward), world y up."""
    f = forward / np.linalg.norm(forward)
    right = np.cross(f, np.array([0.0, 1.0, 0.0]))
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    return np.stack([right, down, f], axis=1)


def quaternion(R):
    """(qx, qy, qz, qw) of a rotation matrix."""
    tr = np.trace(R)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        return np.array([(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s])
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
    q = np.zeros(4)
    q[i] = 0.25 * s
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s
    q[3] = (R[k, j] - R[j, k]) / s
    return q


def trajectory(scene: Scene, frames: int):
    rng = scene.rng
    for _ in range(200):
        start = np.array([rng.uniform(0.4, scene.size[0] - 0.4), rng.uniform(1.1, 1.8), rng.uniform(0.4, scene.size[2] - 0.4)])
        # Look roughly towards the far side of the room, where the furniture is in view.
        to_centre = scene.size / 2 - start
        yaw = np.arctan2(to_centre[0], to_centre[2]) + rng.uniform(-0.6, 0.6)
        step = rng.uniform(0.04, 0.12)
        dyaw = rng.uniform(-0.06, 0.06)
        pitch = rng.uniform(-0.45, -0.1)
        poses, ok = [], True
        for f in range(frames):
            a = yaw + dyaw * f
            fwd = np.array([np.sin(a) * np.cos(pitch), np.sin(pitch), np.cos(a) * np.cos(pitch)])
            pos = start + step * f * np.array([np.sin(yaw + 1.2), 0.0, np.cos(yaw + 1.2)])
            if np.any(pos < 0.3) or np.any(pos > scene.size - 0.3) or scene.inside_furniture(pos):
                ok = False
                break
            poses.append((look_rotation(fwd), pos))
        if ok and all(_open_view(scene, R, pos) for R, pos in (poses[0], poses[-1])):
            return poses
    raise RuntimeError("no free trajectory found")


def _open_view(scene: Scene, R, pos, min_median_m=1.3):
    """Whether the view is not blocked: the median distance over a coarse grid of rays."""
    K = intrinsics(16, 12)
    d, _ = camera_rays(R, 16, 12, K)
    t, _, _, _ = intersect(scene, pos, d)
    return np.median(t) > min_median_m


def render(scene: Scene, R, t, K, noise=None):
    """(u8 RGB, z-depth in metres, mask of the unfamiliar objects' pixels) of the camera at
    rotation R, position t: one ray per pixel centre, the same rays for colour and depth.
    Sensor noise from `noise` (default: the scene's generator, as the train and test splits
    were drawn)."""
    w, h = K["width"], K["height"]
    d, d_cam = camera_rays(R, w, h, K)
    color, tt, unfamiliar = shade(scene, t, d)
    rgb = np.clip(color.reshape(h, w, 3), 0, 1) ** (1 / 2.2)
    rgb = rgb + (scene.rng if noise is None else noise).normal(0, 0.01, rgb.shape)
    z = (tt * d_cam[:, 2]).reshape(h, w)  # z-depth: t along a ray whose camera z is 1
    return np.clip(np.round(rgb * 255), 0, 255).astype(np.uint8), z, unfamiliar.reshape(h, w)


def render_scene(seed: int, n_frames: int):
    """[(rgb, z, R, t)] of one scene's trajectory; depends only on the seed and frame count."""
    scene = Scene(seed)
    K = intrinsics()
    return [(*render(scene, R, t, K)[:2], R, t) for R, t in trajectory(scene, n_frames)]


def place_unfamiliar(scene: Scene, R, pos, rng):
    """One or two cylinders standing on the floor 1.4-3 m ahead of the camera, in view."""
    fwd = R[:, 2] * np.array([1.0, 0.0, 1.0])
    fwd /= np.linalg.norm(fwd)
    right = np.array([fwd[2], 0.0, -fwd[0]])
    for _ in range(rng.integers(1, 3)):
        for _attempt in range(50):
            r = rng.uniform(0.15, 0.35)
            c = pos + fwd * rng.uniform(1.4, 3.0) + right * rng.uniform(-0.6, 0.6)
            c[1] = 0.0
            inside = np.all(c[[0, 2]] > r + 0.05) and np.all(c[[0, 2]] < scene.size[[0, 2]] - r - 0.05)
            if inside and not any(np.hypot(*(c - o["c"])[[0, 2]]) < r + o["r"] for o in scene.cylinders):
                scene.cylinders.append({"c": c, "r": r, "height": rng.uniform(0.5, 1.4), "mat": unfamiliar_material(rng)})
                break


def render_ood_scene(seed: int, n_frames: int):
    """[(rgb with, rgb without, z with, z without, mask, R, t)]: each frame of a test-like
    scene with its own unfamiliar objects and without them, with the same sensor noise."""
    scene = Scene(seed)
    K = intrinsics()
    out = []
    for f, (R, t) in enumerate(trajectory(scene, n_frames)):
        rng = np.random.default_rng([seed, f, 1])
        scene.cylinders = []
        rgb0, z0, _ = render(scene, R, t, K, noise=np.random.default_rng([seed, f, 0]))
        place_unfamiliar(scene, R, t, rng)
        rgb1, z1, mask = render(scene, R, t, K, noise=np.random.default_rng([seed, f, 0]))
        out.append((rgb1, rgb0, z1, z0, mask, R, t))
    return out


def write_ood(out: str, scenes: int | None = None, frames: int | None = None, jobs: int = 1):
    """The ood split: out/with (unfamiliar objects and with/mask/) and out/without."""
    first, n_scenes, n_frames = SPLITS["ood"]
    n_scenes = scenes or n_scenes
    n_frames = frames or n_frames
    K = intrinsics()
    dirs = {k: os.path.join(out, k) for k in ("with", "without")}
    for d in dirs.values():
        for sub in ("rgb", "depth"):
            os.makedirs(os.path.join(d, sub), exist_ok=True)
        with open(os.path.join(d, "intrinsics.json"), "w") as f:
            json.dump(K, f, indent=1)
            f.write("\n")
    os.makedirs(os.path.join(dirs["with"], "mask"), exist_ok=True)
    seeds = [first + s for s in range(n_scenes)]
    pool = multiprocessing.Pool(jobs) if jobs > 1 else None
    work = functools.partial(render_ood_scene, n_frames=n_frames)
    rendered = pool.imap(work, seeds) if pool else (work(s) for s in seeds)
    lines = {"poses": [], "scenes": [], "pairs": []}
    idx = 0
    for seed, frames_of_scene in zip(seeds, rendered):
        for rgb1, rgb0, z1, z0, mask, R, t in frames_of_scene:
            name = f"{idx:06d}.png"
            for key, rgb, z in (("with", rgb1, z1), ("without", rgb0, z0)):
                Image.fromarray(rgb).save(os.path.join(dirs[key], "rgb", name))
                mm = np.clip(np.round(z * 1000), 0, 65535).astype(np.uint16)
                Image.fromarray(mm).save(os.path.join(dirs[key], "depth", name))
            Image.fromarray((mask * 255).astype(np.uint8)).save(os.path.join(dirs["with"], "mask", name))
            q = quaternion(R)
            lines["poses"].append(f"{idx} {t[0]:.9f} {t[1]:.9f} {t[2]:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
            lines["scenes"].append(f"{idx} {seed}")
            idx += 1
    if pool:
        pool.close()
    for d in dirs.values():
        for name in ("poses", "scenes", "pairs"):
            with open(os.path.join(d, f"{name}.txt"), "w") as f:
                f.write("\n".join(lines[name]) + ("\n" if lines[name] else ""))


def write_split(out: str, split: str, scenes: int | None = None, frames: int | None = None, jobs: int = 1):
    first, n_scenes, n_frames = SPLITS[split]
    n_scenes = scenes or n_scenes
    n_frames = frames or n_frames
    K = intrinsics()
    os.makedirs(os.path.join(out, "rgb"), exist_ok=True)
    os.makedirs(os.path.join(out, "depth"), exist_ok=True)
    with open(os.path.join(out, "intrinsics.json"), "w") as f:
        json.dump(K, f, indent=1)
        f.write("\n")
    poses, pairs, scene_of = [], [], []
    idx = 0
    seeds = [first + s for s in range(n_scenes)]
    pool = multiprocessing.Pool(jobs) if jobs > 1 else None
    rendered = pool.imap(functools.partial(render_scene, n_frames=n_frames), seeds) if pool else (render_scene(s, n_frames) for s in seeds)
    for seed, frames_of_scene in zip(seeds, rendered):
        base = idx
        for rgb, z, R, t in frames_of_scene:
            Image.fromarray(rgb).save(os.path.join(out, "rgb", f"{idx:06d}.png"))
            mm = np.clip(np.round(z * 1000), 0, 65535).astype(np.uint16)
            Image.fromarray(mm).save(os.path.join(out, "depth", f"{idx:06d}.png"))
            q = quaternion(R)
            poses.append(f"{idx} {t[0]:.9f} {t[1]:.9f} {t[2]:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
            scene_of.append(f"{idx} {seed}")
            idx += 1
        for i in range(base, idx - 2, 2):
            pairs.append(f"{i} {i + 2}")
    if pool:
        pool.close()
    for name, lines in (("poses.txt", poses), ("pairs.txt", pairs), ("scenes.txt", scene_of)):
        with open(os.path.join(out, name), "w") as f:
            f.write("\n".join(lines) + "\n")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--split", choices=sorted(SPLITS), required=True)
    ap.add_argument("--scenes", type=int, help="number of scenes (default: the split's)")
    ap.add_argument("--frames", type=int, help="frames per scene (default: the split's)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="rendering processes (the output does not depend on it)")
    args = ap.parse_args()
    if args.split == "ood":
        write_ood(args.out, args.scenes, args.frames, args.jobs)
    else:
        write_split(args.out, args.split, args.scenes, args.frames, args.jobs)


if __name__ == "__main__":
    main()
