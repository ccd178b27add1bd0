#!/usr/bin/env bash
# Regenerates the committed results under docs/: the paper's comparison in miniature on the
# synthetic test split (eval tables, plots, metrics against M) and the ICP tables, with the
# shipped models. Needs data/synth-test (weights_tools/synthetic.py --split test).
set -euo pipefail
cd "$(dirname "$0")/.."
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
[ -d data/synth-test ] || "$python" weights_tools/synthetic.py --out data/synth-test --split test
cargo build --release --quiet
bd=./target/release/bayesdepth
mkdir -p docs/eval docs/icp
{
  $bd eval --data data/synth-test --model models/demo_cenc.safetensors --name CEnc --passes 32 --json docs/eval/cenc.json --plots docs/eval/cenc --baseline-from data/synth-train
  $bd eval --data data/synth-test --model models/cdec.safetensors --name CDec --passes 32 --json docs/eval/cdec.json --plots docs/eval/cdec
  $bd eval --data data/synth-test --model models/ensemble.safetensors --name Ensemble --passes 1 --json docs/eval/ensemble.json --plots docs/eval/ensemble
} | awk 'NR == 1 || !/^Model/' | tee docs/eval/table.txt
# Metrics against M (the paper's Fig. 4) on the first 80 test frames.
$bd eval --data data/synth-test --model models/demo_cenc.safetensors --name CEnc --passes 1,2,4,8,16,32 --limit 80 --json docs/eval/cenc_vs_m.json --plots docs/eval/cenc_vs_m | tee docs/eval/cenc_vs_m.txt
$bd eval --data data/synth-test --model models/cdec.safetensors --name CDec --passes 1,2,4,8,16,32 --limit 80 --json docs/eval/cdec_vs_m.json --plots docs/eval/cdec_vs_m | tee docs/eval/cdec_vs_m.txt
# MC dropout with 16 passes; the ensemble with one pass per member.
$bd icp --data data/synth-test --model models/demo_cenc.safetensors --passes 16 --json docs/icp/demo_cenc.json | tee docs/icp/demo_cenc.txt
$bd icp --data data/synth-test --model models/ensemble.safetensors --passes 1 --json docs/icp/ensemble.json | tee docs/icp/ensemble.txt
$bd icp --data data/synth-test --model models/ensemble.safetensors --passes 1 --oracle --json docs/icp/oracle.json | tee docs/icp/oracle.txt

