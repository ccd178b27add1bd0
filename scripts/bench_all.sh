#!/usr/bin/env bash
# Every benchmark behind docs/performance.md, one after the other on an otherwise idle
# machine; outputs under docs/perf/.
set -euo pipefail
cd "$(dirname "$0")/.."
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
cargo build --release --quiet
mkdir -p docs/perf
bd=./target/release/bayesdepth
cargo bench --bench conv2d 2>/dev/null | grep -A5 '^conv2d on' | tee docs/perf/conv2d.txt
$bd bench --synthetic paper --size 192x256 --passes 1,8 --runs 5 --no-shader-cache --profile --json docs/perf/paper_192x256.json 2>/dev/null | tee docs/perf/paper_192x256.txt
$bd bench --synthetic paper --size 192x256 --passes 1 --runs 3 --json docs/perf/paper_192x256_warm.json 2>/dev/null | tee docs/perf/paper_192x256_warm.txt
$bd bench --synthetic paper --size 480x640 --passes 1 --runs 3 --json docs/perf/paper_480x640.json 2>/dev/null | tee docs/perf/paper_480x640.txt
$bd bench --passes 1,16 --runs 5 --json docs/perf/demo.json 2>/dev/null | tee docs/perf/demo.txt
"$python" weights_tools/bench_torch.py --widths paper --size 192x256 --runs 5 --json docs/perf/torch_192x256.json | tee docs/perf/torch.txt
"$python" weights_tools/bench_torch.py --widths paper --size 480x640 --runs 3 --json docs/perf/torch_480x640.json | tee -a docs/perf/torch.txt
cargo bench --bench bayes 2>/dev/null | tee docs/perf/bayes.txt
