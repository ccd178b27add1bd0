#!/usr/bin/env python3
# Normalized A/B (docs/perf/amd-epyc-zen5/gemm_cstep8_sets.txt): each kernel divided by the reference kernels of
# the same `bench --profile` run, so that a slow stretch of the host that slows a whole run cancels out (it does not
# cancel what changes within one run).
"""A/B of kernels normalized by reference kernels of the same run (noise-robust on a loud host).
usage: norm.py ROUNDS BATCH REFREGEX BIN..."""
import json, re, statistics, subprocess, sys, tempfile, os
rounds, batch, ref = int(sys.argv[1]), sys.argv[2], re.compile(sys.argv[3])
bins = sys.argv[4:]
data = {b: [] for b in bins}
tmp = tempfile.mkdtemp()
for r in range(rounds):
    for b in bins:
        out = os.path.join(tmp, "p.json")
        subprocess.run([b, "bench", "--synthetic", "paper", "--size", "192x256", "--passes", "1", "--runs", "1",
                        "--batch", batch, "--profile", "--json", out], check=True, capture_output=True)
        prof = json.load(open(out))["profile"]
        times = {}
        for t in prof:
            key = t["label"] + (" / " + t["stage"] if t.get("stage") else "")
            times[key] = t["seconds"] * 1e3
        refsum = sum(v for k, v in times.items() if ref.search(k) and " / " not in k)
        data[b].append((refsum, times))
keys = list(data[bins[0]][0][1].keys())
print(f"median over {rounds} rounds of (kernel ms / reference kernels' ms in the same run) x the reference's median ms; batch {batch}; ref /{sys.argv[3]}/")
print(f"{'kernel':40}" + "".join(f"{os.path.basename(b):>10}" for b in bins))
refmed = statistics.median(r for b in bins for r, _ in data[b])
tot = {b: 0.0 for b in bins}
for k in keys:
    row = []
    for b in bins:
        vals = [t.get(k, float('nan')) / rs * refmed for rs, t in data[b]]
        m = statistics.median(vals)
        row.append(m)
        if " / " not in k: tot[b] += m
    print(f"{k:40}" + "".join(f"{v:10.2f}" for v in row))
print(f"{'sum (normalized)':40}" + "".join(f"{tot[b]:10.2f}" for b in bins))
print(f"{'reference ms (median)':40}" + "".join(f"{statistics.median(r for r,_ in data[b]):10.2f}" for b in bins))
