#!/usr/bin/env bash
# Regenerates the synthetic dataset and retrains the shipped models (models/) on the CPU.
# Every model gets the same data and budget: 12 epochs over the 1920 training images on one
# thread (about 15 minutes per model on this 2-core machine, two trainings at once).
set -euo pipefail
cd "$(dirname "$0")/.."
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
[ -d data/synth-train ] || "$python" weights_tools/synthetic.py --out data/synth-train --split train
[ -d data/synth-test ] || "$python" weights_tools/synthetic.py --out data/synth-test --split test
common=(--data data/synth-train --epochs 12 --threads 1 --f16 --checkpoint-dir data/checkpoints)
train() { "$python" -u weights_tools/train.py "${common[@]}" "$@"; }
(
  train --variant CEnc --p 0.2 --seeds 0 --out models/demo_cenc.safetensors
  train --variant none --seeds 0 1 --out data/checkpoints/ensemble_a.safetensors
) > data/train_a.log 2>&1 &
a=$!
(
  train --variant CDec --p 0.2 --seeds 0 --out models/cdec.safetensors
  train --variant none --seeds 2 --out data/checkpoints/ensemble_b.safetensors
) > data/train_b.log 2>&1 &
b=$!
wait $a $b
"$python" weights_tools/export.py --f16 --out models/ensemble.safetensors \
  data/checkpoints/ensemble_a_seed0.pt data/checkpoints/ensemble_a_seed1.pt data/checkpoints/ensemble_b_seed2.pt
echo "trained: models/demo_cenc.safetensors models/cdec.safetensors models/ensemble.safetensors"
