"""Mean and spread over training seeds of `bayesdepth eval --json` results.

    python weights_tools/seed_spread.py --out docs/eval/seed_spread.txt \\
        CEnc=docs/eval/cenc.json,docs/eval/seeds/cenc_seed1.json,docs/eval/seeds/cenc_seed2.json \\
        CDec=docs/eval/cdec.json,docs/eval/seeds/cdec_seed1.json,docs/eval/seeds/cdec_seed2.json

One line per variant and metric: the value of each seed, the mean, the sample standard
deviation and the range (max - min); then, for two variants, each metric's difference of
means against the larger of the two ranges.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

METRICS = [
    ("Abs Rel", lambda r: r["depth"]["abs_rel"], "lower"),
    ("RMSE", lambda r: r["depth"]["rmse"], "lower"),
    ("d<1.25", lambda r: r["depth"]["a1"], "higher"),
    ("AUCE", lambda r: r["uncertainty"]["auce"], "lower"),
    ("AUSE", lambda r: r["uncertainty"]["ause_rmse"], "lower"),
    ("Spearman", lambda r: r["uncertainty"]["spearman_error_sigma"], "higher"),
]


def emit(lines: list[str], path: str):
    """Prints the lines and writes them to `path`."""
    text = "\n".join(lines) + "\n"
    print(text, end="")
    with open(path, "w") as f:
        f.write(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("variants", nargs="+", help="NAME=seed0.json,seed1.json,...")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    values = {}
    lines = []
    for spec in args.variants:
        name, files = spec.split("=", 1)
        rows = []
        for f in files.split(","):
            d = json.load(open(f))
            assert len(d["rows"]) == 1, f"{f}: expected one row (one M)"
            rows.append(d["rows"][0])
        passes = {r["passes"] for r in rows}
        frames = {r["images"] for r in rows}
        lines.append(f"{name}: {len(rows)} seeds, M = {sorted(passes)}, {sorted(frames)} test frames")
        values[name] = {}
        for metric, get, _ in METRICS:
            v = np.array([get(r) for r in rows])
            values[name][metric] = v
            per_seed = " ".join(f"{x:.4f}" for x in v)
            lines.append(f"  {metric:<9} seeds {per_seed}  mean {v.mean():.4f}  std {v.std(ddof=1):.4f}  range {np.ptp(v):.4f}")
    names = list(values)
    if len(names) == 2:
        a, b = names
        lines.append(f"{a} against {b}: difference of means, and whether it exceeds both ranges over seeds")
        for metric, _, better in METRICS:
            va, vb = values[a][metric], values[b][metric]
            diff = va.mean() - vb.mean()
            spread = max(np.ptp(va), np.ptp(vb))
            wins = (diff < 0) == (better == "lower")
            who = a if wins else b
            separated = va.max() < vb.min() or vb.max() < va.min()
            lines.append(f"  {metric:<9} {diff:+.4f} ({who} better; larger range {spread:.4f}; "
                         f"{'the seeds do not overlap' if separated else 'the seeds overlap'})")
    emit(lines, args.out)


if __name__ == "__main__":
    main()
