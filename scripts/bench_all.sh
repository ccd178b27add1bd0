#!/usr/bin/env bash
# Every benchmark behind docs/performance.md, one after the other, on an otherwise idle
# machine (nothing else building, training or benchmarking), into one folder per machine:
#   bash scripts/bench_all.sh docs/perf/NAME
# machine.txt there records the CPU (lscpu's model and whether it has AVX-512), the adapter and
# the Mesa version, so that every number in the folder carries its machine.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:?usage: bash scripts/bench_all.sh docs/perf/NAME}"
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
cargo build --release --quiet
mkdir -p "$out"
bd=./target/release/bayesdepth
{
  echo "date: $(date -u +%Y-%m-%dT%H:%MZ)"
  echo "commit: $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- src shaders crates || echo ' (with local changes)')"
  echo "cpu: $(lscpu | sed -n 's/^Model name: *//p') (family $(lscpu | sed -n 's/^CPU family: *//p'), model $(lscpu | sed -n 's/^Model: *//p')), $(nproc) cores"
  grep -q avx512f /proc/cpuinfo && echo "isa: AVX-512 (avx512f)" || echo "isa: AVX2, no AVX-512 (no avx512f)"
  echo "mesa-vulkan-drivers: $(dpkg-query -W -f '${Version}' mesa-vulkan-drivers 2>/dev/null || echo 'not from Debian')"
  $bd info 2>/dev/null | grep -i -m3 'adapter\|driver' || true
} | tee "$out/machine.txt"
cargo bench --bench conv2d 2>/dev/null | grep -A5 '^conv2d on' | tee "$out/conv2d.txt"
$bd bench --synthetic paper --size 192x256 --passes 1,8 --runs 5 --no-shader-cache --profile --json "$out/paper_192x256.json" 2>/dev/null | tee "$out/paper_192x256.txt"
$bd bench --synthetic paper --size 192x256 --passes 1 --runs 3 --json "$out/paper_192x256_warm.json" 2>/dev/null | tee "$out/paper_192x256_warm.txt"
$bd bench --synthetic paper --size 480x640 --passes 1 --runs 3 --json "$out/paper_480x640.json" 2>/dev/null | tee "$out/paper_480x640.txt"
$bd bench --passes 1,16 --runs 5 --json "$out/demo.json" 2>/dev/null | tee "$out/demo.txt"
"$python" weights_tools/bench_torch.py --widths paper --size 192x256 --runs 5 --json "$out/torch_192x256.json" | tee "$out/torch.txt"
"$python" weights_tools/bench_torch.py --widths paper --size 192x256 --runs 5 --batch 8 --json "$out/torch_192x256_b8.json" | tee -a "$out/torch.txt"
"$python" weights_tools/bench_torch.py --widths paper --size 480x640 --runs 3 --json "$out/torch_480x640.json" | tee -a "$out/torch.txt"
cargo bench --bench bayes 2>/dev/null | tee "$out/bayes.txt"
