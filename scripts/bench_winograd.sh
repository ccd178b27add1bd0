#!/usr/bin/env bash
# Winograd convs against direct ones, in one sitting on one release binary: `bayesdepth bench`
# on the full-width synthetic network (encoder 64-512, decoder 16-256) at 192x256, M = 1 and
# 8, alternating the BAYESDEPTH_WINOGRAD settings of SETTINGS (default "off f2 f4") ROUNDS
# times (default 3), on each Mesa named (default `system`, the system's lavapipe; `25`, Mesa
# 25 through scripts/mesa25.sh). Prints each run's probe, times and memory, labelled, then
# per Mesa and layer the least time of the profiled batch (GPU timestamps, the least of the
# rounds: the steadier figure on a noisy machine) for each setting. Run it on an idle
# machine.
#   [SETTINGS="off auto"] bash scripts/bench_winograd.sh [ROUNDS] [system] [25]
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${1:-3}"
shift || true
mesas=("$@")
if [ "${#mesas[@]}" = 0 ]; then mesas=(system); fi
read -r -a settings <<< "${SETTINGS:-off f2 f4}"
cargo build --release --quiet -p bayesdepth-cli
bd=target/release/bayesdepth
out="$(mktemp -d)"
echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | xargs), $(nproc) cores," \
  "avx512f: $(grep -q avx512f /proc/cpuinfo && echo yes || echo no); $(date -u +%FT%TZ); $(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo ' with uncommitted changes')"
for mesa in "${mesas[@]}"; do
  icd=()
  if [ "$mesa" = 25 ]; then icd=(env VK_ICD_FILENAMES="$(bash scripts/mesa25.sh | tail -n 1)"); fi
  for r in $(seq "$rounds"); do
    for w in "${settings[@]}"; do
      "${icd[@]}" env BAYESDEPTH_WINOGRAD="$w" "$bd" bench --synthetic paper --size 192x256 \
        --passes 1,8 --runs 3 --profile 2>/dev/null > "$out/$mesa-$w-$r.txt"
      grep -E '^(driver|fma probe|pass \(M=1\)|M=8|gpu memory)' "$out/$mesa-$w-$r.txt" | tr '\n' ' ' \
        | sed "s/^/round $r, mesa $mesa, winograd $w: /"
      echo
    done
  done
  echo "mesa $mesa: least ms per layer over $rounds rounds (profile of one batch), ${settings[*]}:"
  PYTHONPATH="scripts${PYTHONPATH:+:$PYTHONPATH}" python3 - "$out" "$mesa" "$rounds" "${settings[@]}" <<'EOF'
import sys, pathlib
from profile_ab import STAGE, parse
out, mesa, rounds, settings = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
def layers(path):
    # Each layer's line (a Winograd conv's sums its stages, which are left out).
    kernels, _ = parse(pathlib.Path(path).read_text())
    return {name: ms for name, ms in kernels.items() if STAGE not in name}
best = {}
for w in settings:
    for r in range(1, rounds + 1):
        for name, ms in layers(f"{out}/{mesa}-{w}-{r}.txt").items():
            key = (name, w)
            best[key] = min(best.get(key, ms), ms)
names = [n for (n, w) in best if w == settings[0]]
total = {w: 0.0 for w in settings}
for n in names:
    row = [best.get((n, w)) for w in settings]
    for w, v in zip(settings, row):
        total[w] += v or 0.0
    print(f"  {n:<28}" + "".join(f"{v:10.2f}" if v is not None else "         -" for v in row))
print(f"  {'sum':<28}" + "".join(f"{total[w]:10.2f}" for w in settings))
EOF
done
rm -rf "$out"
