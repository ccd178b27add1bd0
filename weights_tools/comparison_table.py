"""The comparison table of docs/results.md (the paper's Table I/II in miniature) from the
JSON files of `bayesdepth eval --json` and `bayesdepth bench --json`.

    python weights_tools/comparison_table.py --out docs/eval/table.txt \\
        --verdicts docs/eval/verdicts.txt --reference CEnc \\
        CEnc=docs/eval/cenc.json,docs/eval/seeds/cenc_seed1.json,docs/eval/seeds/cenc_seed2.json@data/memory/cenc.json \\
        FEnc=docs/eval/variants/fenc.json@data/memory/fenc.json ...

Each argument is NAME=EVAL[,EVAL...]@BENCH: one eval file per training seed (each with one
row, one M) and the bench file whose GPU memory goes in the last column. A cell over several
seeds is the mean with the sample standard deviation after it; the constant baseline of the
first file closes the table. --verdicts writes, for each model against the reference, every
metric's difference and whether it is larger than the training noise: the largest range
(max - min) over seeds among the models that have several seeds.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from seed_spread import METRICS as SEED_METRICS, emit

# (column, value of an eval row, which direction is better): seed_spread.py's, with Sq Rel.
METRICS = SEED_METRICS[:1] + [("Sq Rel", lambda r: r["depth"]["sq_rel"], "lower")] + SEED_METRICS[1:]


def read_row(path):
    d = json.load(open(path))
    assert len(d["rows"]) == 1, f"{path}: expected one row (one M)"
    return d["rows"][0], d


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("models", nargs="+", help="NAME=EVAL[,EVAL...]@BENCH")
    ap.add_argument("--out", required=True)
    ap.add_argument("--verdicts", help="where to write each model against --reference")
    ap.add_argument("--reference", default="CEnc")
    args = ap.parse_args()

    models = {}
    baseline = None
    for spec in args.models:
        name, rest = spec.split("=", 1)
        evals, bench = rest.rsplit("@", 1)
        rows = []
        for f in evals.split(","):
            row, doc = read_row(f)
            rows.append(row)
            baseline = baseline or doc["constant_baseline"]
        memory = json.load(open(bench))
        models[name] = {
            "rows": rows,
            "values": {m: np.array([get(r) for r in rows]) for m, get, _ in METRICS},
            "samples": sorted({r["samples"] for r in rows}),
            "frames": sorted({r["images"] for r in rows}),
            "memory_mib": sum(memory["memory"].values()) / 2**20,
            "memory_batch": memory["batch"],
            "memory_size": f"{memory['height']}x{memory['width']}",
        }

    def cell(v):
        if len(v) == 1:
            return f"{v[0]:.4f}"
        return f"{v.mean():.4f}±{v.std(ddof=1):.4f}"

    width = 16
    header = f"{'Model':<9} {'seeds':>5} {'M':>3} " + " ".join(f"{m:>{width}}" for m, _, _ in METRICS)
    header += f" {'GPU MiB':>9}"
    lines = [header]
    for name, m in models.items():
        samples = ",".join(str(s) for s in m["samples"])
        line = f"{name:<9} {len(m['rows']):>5} {samples:>3} "
        line += " ".join(f"{cell(m['values'][k]):>{width}}" for k, _, _ in METRICS)
        lines.append(line + f" {m['memory_mib']:>9.1f}")
    b = baseline["metrics"]
    base_cells = {"Abs Rel": b["abs_rel"], "Sq Rel": b["sq_rel"], "RMSE": b["rmse"], "d<1.25": b["a1"]}
    line = f"{'constant':<9} {'-':>5} {'-':>3} "
    line += " ".join(f"{(f'{base_cells[k]:.4f}' if k in base_cells else '-'):>{width}}" for k, _, _ in METRICS)
    lines.append(line + f" {'-':>9}")
    sizes = {(m["memory_size"], m["memory_batch"]) for m in models.values()}
    frames = sorted({f for m in models.values() for f in m["frames"]})
    frames_text = ", ".join(str(f) for f in frames)
    sizes_text = "; ".join(f"input {size}, {b} sample(s) per dispatch" for size, b in sorted(sizes))
    lines.append(
        f"constant: {baseline['depth_m']:.3f} m everywhere (the training split's mean). "
        f"{frames_text} test frames. Cells over several seeds: mean±std. GPU MiB: `bayesdepth "
        f"bench --synthetic paper` (the paper's widths), {sizes_text}."
    )
    emit(lines, args.out)

    if args.verdicts:
        ref = models[args.reference]
        seeded = [n for n, m in models.items() if len(m["rows"]) > 1]
        noise = {k: max(np.ptp(models[n]["values"][k]) for n in seeded) for k, _, _ in METRICS}
        out = [
            f"Each model against {args.reference} (mean over its seeds): difference of means, the better "
            f"one, and whether the difference is larger than the training noise, the largest range over "
            f"seeds of {', '.join(seeded)}.",
            "noise: " + ", ".join(f"{k} {noise[k]:.4f}" for k, _, _ in METRICS),
        ]
        for name, m in models.items():
            if name == args.reference:
                continue
            out.append(f"{name} (memory {m['memory_mib'] / ref['memory_mib']:.2f}x {args.reference}'s):")
            for k, _, better in METRICS:
                diff = m["values"][k].mean() - ref["values"][k].mean()
                ref_wins = (diff > 0) == (better == "lower")
                who = args.reference if ref_wins else name
                size = "larger than the noise" if abs(diff) > noise[k] else "within the noise"
                out.append(f"  {k:<9} {diff:+.4f} ({who} better, {size})")
        emit(out, args.verdicts)


if __name__ == "__main__":
    main()
