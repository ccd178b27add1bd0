#!/usr/bin/env bash
# bayesdepth on its adapter vs the reference PyTorch model on the CPU, same widths and size,
# one run after the other on the same machine; prints both and the ratio, for one pass and for
# M = 8 CEnc samples (bayesdepth with its automatic batch, PyTorch as one batch of 8).
#   bash scripts/bench_compare.sh [paper|demo] [HxW] [ROUNDS]
# With ROUNDS > 1 the three runs (bayesdepth, PyTorch's one image, its batch of 8) alternate
# ROUNDS times, each round's ratios are printed, and a summary gives the ratios of the least
# times over all rounds beside the median of the rounds' ratios: on a shared host a
# neighbour's load only ever adds time, and it may land on either side of one round.
set -euo pipefail
cd "$(dirname "$0")/.."
widths="${1:-paper}"
size="${2:-192x256}"
rounds="${3:-1}"
case "$rounds" in
  '' | *[!0-9]* | 0) echo "bench_compare.sh: ROUNDS must be a whole number of at least 1, got '$rounds'" >&2; exit 2 ;;
esac
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
cargo build --release --quiet
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
for r in $(seq 1 "$rounds"); do
  [ "$rounds" -eq 1 ] || echo "== round $r of $rounds"
  ./target/release/bayesdepth bench --synthetic "$widths" --size "$size" --passes 1,8 --runs 5 --json "$tmp/gpu$r.json"
  "$python" weights_tools/bench_torch.py --widths "$widths" --size "$size" --runs 5 --json "$tmp/torch$r.json"
  "$python" weights_tools/bench_torch.py --widths "$widths" --size "$size" --runs 5 --batch 8 --json "$tmp/torch8_$r.json"
done
"$python" - "$tmp" "$rounds" <<'PY'
import json, statistics, sys
tmp, rounds = sys.argv[1], int(sys.argv[2])
load = lambda name: json.load(open(f"{tmp}/{name}.json"))
runs = [(load(f"gpu{r}"), load(f"torch{r}"), load(f"torch8_{r}")) for r in range(1, rounds + 1)]
def eight(g):
    return next(p for p in g["predictions"] if p["passes"] == 8)
ratios = []
for r, (g, t, t8) in enumerate(runs, 1):
    one, m8 = g["pass"]["median_s"] / t["median_s"], eight(g)["median_s"] / t8["median_s"]
    ratios.append((one, m8))
    label = f"round {r}: " if rounds > 1 else ""
    print(f"{label}one pass: bayesdepth {g['pass']['median_s'] * 1e3:.1f} ms on {g['adapter']}, "
          f"{t['framework']} {t['median_s'] * 1e3:.1f} ms: ratio {one:.2f}x")
    print(f"{label}M = 8 (CEnc): bayesdepth {eight(g)['median_s'] * 1e3:.1f} ms at batch {g['batch']}, "
          f"{t8['framework']} {t8['median_s'] * 1e3:.1f} ms as one batch of 8: ratio {m8:.2f}x")
if rounds > 1:
    least = lambda xs: min(xs) * 1e3
    g1, t1 = least(g["pass"]["min_s"] for g, _, _ in runs), least(t["min_s"] for _, t, _ in runs)
    g8, t8 = least(eight(g)["min_s"] for g, _, _ in runs), least(t["min_s"] for _, _, t in runs)
    probes = [g["fma_probe_gflops"] for g, _, _ in runs if g.get("fma_probe_gflops")]
    print(f"over {rounds} rounds, least times: one pass {g1:.1f} ms against {t1:.1f} "
          f"({g1 / t1:.2f}x), M = 8 {g8:.1f} ms against {t8:.1f} ({g8 / t8:.2f}x); "
          f"median of the rounds' ratios {statistics.median(o for o, _ in ratios):.2f}x and "
          f"{statistics.median(m for _, m in ratios):.2f}x"
          + (f"; FMA probe {min(probes):.1f}-{max(probes):.1f} GFLOP/s" if probes else ""))
PY
