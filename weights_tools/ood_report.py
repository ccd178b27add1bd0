"""The out-of-distribution test (the paper's Fig. 3): epistemic and aleatoric standard
deviation inside unfamiliar objects against the same pixels of the frame without them.

    python weights_tools/ood_report.py --data data/synth-ood --bayesdepth target/release/bayesdepth \\
        --model CEnc=models/demo_cenc.safetensors@32 --model Ensemble=models/ensemble.safetensors@1 \\
        --out docs/eval/ood --figure CEnc

Runs `bayesdepth predict` (seed 0) on data/synth-ood/with/rgb and without/rgb for every
model (NAME=FILE[,FILE...]@PASSES; several files make an ensemble), then averages over every
masked pixel of every frame (with/mask); `epi/d` is the ratio of the epistemic standard
deviation relative to the predicted depth (the objects stand nearer than what they hide, and
the spread of a depth grows with it), `epi rose` the frames whose mean epistemic standard
deviation inside the objects rose. Writes OUT.txt (the table), OUT.json and, for the
--figure model, OUT.png: three frames with input, depth, epistemic standard deviation with
and without the objects (one colour range for both, the objects outlined) and aleatoric.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile

import numpy as np
from PIL import Image

import figure


def predict(bd: str, files: list[str], passes: int, images: list[str], out: str):
    args = [bd, "predict", *images, "--passes", str(passes), "--seed", "0", "--out", out]
    for f in files:
        args += ["--model", f]
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def planes(folder: str, stem: str):
    return {k: np.load(os.path.join(folder, f"{stem}_{k}.npy")) for k in ("depth", "epistemic", "aleatoric")}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="the ood split (synthetic.py --split ood)")
    ap.add_argument("--bayesdepth", required=True, help="the CLI binary")
    ap.add_argument("--model", action="append", required=True, help="NAME=FILE[,FILE...]@PASSES")
    ap.add_argument("--out", required=True, help="path prefix of the .txt, .json and .png")
    ap.add_argument("--figure", help="the model whose examples OUT.png shows")
    args = ap.parse_args()
    names = sorted(os.listdir(os.path.join(args.data, "with", "rgb")))
    stems = [os.path.splitext(n)[0] for n in names]
    masks = {s: np.array(Image.open(os.path.join(args.data, "with", "mask", f"{s}.png"))) > 0 for s in stems}
    rows, results = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.model:
            name, rest = spec.split("=", 1)
            files, passes = rest.rsplit("@", 1)
            files = files.split(",")
            per = {}
            for key in ("with", "without"):
                out = os.path.join(tmp, name, key)
                predict(args.bayesdepth, files, int(passes), [os.path.join(args.data, key, "rgb", n) for n in names], out)
                per[key] = {s: planes(out, s) for s in stems}
            sums = {k: {"with": 0.0, "without": 0.0} for k in ("epistemic", "aleatoric", "epistemic_rel")}
            rose = 0
            pixels = 0
            for s in stems:
                m = masks[s]
                if not m.any():
                    continue
                pixels += int(m.sum())
                inside = {}
                for k in sums:
                    for key in ("with", "without"):
                        std = np.sqrt(np.maximum(per[key][s][k.removesuffix("_rel")][m], 0.0))
                        if k == "epistemic_rel":  # relative to the predicted depth there
                            std = std / np.maximum(per[key][s]["depth"][m], 1e-3)
                        sums[k][key] += float(std.sum())
                        inside[(k, key)] = float(std.mean())
                rose += inside[("epistemic", "with")] > inside[("epistemic", "without")]
            frames = sum(1 for s in stems if masks[s].any())
            r = {k: {key: sums[k][key] / pixels for key in ("with", "without")} for k in sums}
            for k in r:
                r[k]["ratio"] = r[k]["with"] / r[k]["without"]
            r.update({"passes": int(passes), "models": files, "frames": frames, "pixels": pixels,
                      "frames_epistemic_rose": int(rose)})
            results[name] = r
            rows.append(
                f"{name:<10} {int(passes):>2} {r['epistemic']['without']:>9.4f} {r['epistemic']['with']:>9.4f} "
                f"{r['epistemic']['ratio']:>6.2f}x {r['aleatoric']['without']:>9.4f} {r['aleatoric']['with']:>9.4f} "
                f"{r['aleatoric']['ratio']:>6.2f}x {r['epistemic_rel']['ratio']:>6.2f}x {rose:>4}/{frames}")
            if name == args.figure:
                fig_planes, fig_name = per, name
        header = (f"Inside the unfamiliar objects ({pixels} pixels of {frames} frames, data {args.data}): mean standard deviation (m)\n"
                  f"{'Model':<10} {'M':>2} {'epi w/o':>9} {'epi with':>9} {'ratio':>7} {'ale w/o':>9} {'ale with':>9} {'ratio':>7} {'epi/d':>7} {'epi rose':>9}")
        text = header + "\n" + "\n".join(rows) + "\n"
        print(text, end="")
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out + ".txt", "w") as f:
            f.write(text)
        with open(args.out + ".json", "w") as f:
            json.dump({"data": args.data, "unit": "m (standard deviation)", "models": results}, f, indent=1)
            f.write("\n")
        if args.figure:
            # Three frames where the objects are large: the largest masks of the first 30.
            picks = sorted(stems[:30], key=lambda s: -masks[s].sum())[:3]
            picks.sort()
            rows_fig = []
            for s in picks:
                w, wo, m = fig_planes["with"][s], fig_planes["without"][s], masks[s]
                rgb = np.array(Image.open(os.path.join(args.data, "with", "rgb", f"{s}.png")).convert("RGB"))
                epi_w, epi_wo = np.sqrt(np.maximum(w["epistemic"], 0)), np.sqrt(np.maximum(wo["epistemic"], 0))
                ale = np.sqrt(np.maximum(w["aleatoric"], 0))
                elo, ehi = 0.0, float(np.percentile(np.concatenate([epi_w.ravel(), epi_wo.ravel()]), 99))
                dlo, dhi = float(np.percentile(w["depth"], 1)), float(np.percentile(w["depth"], 99))
                alo, ahi = float(np.percentile(ale, 1)), float(np.percentile(ale, 99))
                rows_fig.append([
                    figure.Panel(rgb),
                    figure.Panel(figure.colorize(w["depth"], dlo, dhi), dlo, dhi, "m"),
                    figure.Panel(figure.outline(figure.colorize(epi_w, elo, ehi), m), elo, ehi, "m"),
                    figure.Panel(figure.outline(figure.colorize(epi_wo, elo, ehi), m), elo, ehi, "m"),
                    figure.Panel(figure.outline(figure.colorize(ale, alo, ahi), m), alo, ahi, "m"),
                ])
            titles = ["Input (unfamiliar objects)", "Depth", "Epistemic std", "Epistemic std, without", "Aleatoric std"]
            img = figure.grid(rows_fig, titles, row_labels=[f"frame {s}\n{fig_name}" for s in picks])
            img.save(args.out + ".png")


if __name__ == "__main__":
    main()
