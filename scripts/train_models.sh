#!/usr/bin/env bash
# Regenerates the synthetic dataset and retrains the shipped models (models/) on the CPU.
# Every model gets the same data and budget: 8 epochs over the 6000 training images (1500
# rooms, 4 frames each) on one thread. The MC dropout models train two at once (about 17
# minutes each on this 2-core machine), then the ensemble's three members at once (about 26
# minutes for all three).
set -euo pipefail
cd "$(dirname "$0")/.."
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
[ -d data/synth-train ] || "$python" weights_tools/synthetic.py --out data/synth-train --split train
[ -d data/synth-test ] || "$python" weights_tools/synthetic.py --out data/synth-test --split test
common=(--data data/synth-train --epochs 8 --threads 1 --f16 --checkpoint-dir data/checkpoints)
train() { "$python" -u weights_tools/train.py "${common[@]}" "$@"; }
train --variant CEnc --p 0.2 --seeds 0 --out models/demo_cenc.safetensors > data/train_demo.log 2>&1 &
a=$!
train --variant CDec --p 0.2 --seeds 0 --out models/cdec.safetensors > data/train_cdec.log 2>&1 &
b=$!
wait $a $b
members=()
for seed in 0 1 2; do
  train --variant none --seeds $seed --out data/checkpoints/ensemble_m$seed.safetensors > data/train_ens_$seed.log 2>&1 &
  members+=($!)
done
wait "${members[@]}"
"$python" weights_tools/export.py --f16 --out models/ensemble.safetensors \
  data/checkpoints/ensemble_m0_seed0.pt data/checkpoints/ensemble_m1_seed1.pt data/checkpoints/ensemble_m2_seed2.pt
echo "trained: models/demo_cenc.safetensors models/cdec.safetensors models/ensemble.safetensors"
