#!/usr/bin/env bash
# Regenerates the synthetic dataset and retrains the models on the CPU (docs/specification.md section 9).
# Every model gets the same data and budget: 8 epochs over the 6000 training images (1500
# rooms, 4 frames each) on one thread, two models at a time (about 17 minutes each on this
# 2-core machine).
#
#   bash scripts/train_models.sh              the shipped models and the comparison set
#   bash scripts/train_models.sh shipped      models/demo_cenc, cdec and ensemble (3 members)
#   bash scripts/train_models.sh comparison   models/comparison/: the other dropout placements
#                                             (FEnc, LEnc, FDec, LDec, CEncCDec), CEnc and CDec
#                                             with seeds 1 and 2, ensemble members 3 and 4
#
# Each model writes NAME.train.json beside itself with the command that trained it.
# BAYESDEPTH_TRAIN_JOBS sets how many train at once (default 2, one per core). A model whose
# NAME.safetensors and NAME.train.json both exist is kept, not retrained (an interrupted run
# resumes where it stopped); BAYESDEPTH_TRAIN_AGAIN=1 retrains everything.
set -euo pipefail
cd "$(dirname "$0")/.."
what="${1:-all}"
case "$what" in all|shipped|comparison) ;; *) echo "usage: $0 [all|shipped|comparison]" >&2; exit 2 ;; esac
python="$(bash weights_tools/setup_venv.sh | tail -n 1)"
[ -d data/synth-train ] || "$python" weights_tools/synthetic.py --out data/synth-train --split train
[ -d data/synth-test ] || "$python" weights_tools/synthetic.py --out data/synth-test --split test
mkdir -p data/logs
jobs_max="${BAYESDEPTH_TRAIN_JOBS:-2}"
common=(--data data/synth-train --epochs 8 --threads 1 --f16 --checkpoint-dir data/checkpoints)
running=()
# train LOG ARGS...: starts one training in the background, at most $jobs_max at a time.
train() {
  local log="$1"; shift
  local out="" prev=""
  for arg in "$@"; do [ "$prev" = --out ] && out="$arg"; prev="$arg"; done
  if [ "${BAYESDEPTH_TRAIN_AGAIN:-0}" != 1 ] && [ -n "$out" ] && [ -f "$out" ] \
    && [ -f "${out%.safetensors}.train.json" ]; then
    echo "kept: $out (trained already)"
    return
  fi
  while [ "$(jobs -rp | wc -l)" -ge "$jobs_max" ]; do wait -n; done
  "$python" -u weights_tools/train.py "${common[@]}" "$@" > "data/logs/$log.log" 2>&1 &
  running+=($!)
}
# Waits for every started training; fails if any did.
finish() {
  local pid
  for pid in "${running[@]}"; do wait "$pid"; done
  running=()
}
if [ "$what" != comparison ]; then
  train demo_cenc --variant CEnc --p 0.2 --seeds 0 --out models/demo_cenc.safetensors
  train cdec --variant CDec --p 0.2 --seeds 0 --out models/cdec.safetensors
  for seed in 0 1 2; do
    train ensemble_m$seed --variant none --seeds $seed --out data/checkpoints/ensemble_m$seed.safetensors
  done
  finish
  "$python" weights_tools/export.py --f16 --out models/ensemble.safetensors \
    data/checkpoints/ensemble_m0_seed0.pt data/checkpoints/ensemble_m1_seed1.pt data/checkpoints/ensemble_m2_seed2.pt
  echo "trained: models/demo_cenc.safetensors models/cdec.safetensors models/ensemble.safetensors"
fi
if [ "$what" != shipped ]; then
  out=models/comparison
  for seed in 1 2; do
    train cenc_seed$seed --variant CEnc --p 0.2 --seeds $seed --out $out/cenc_seed$seed.safetensors
    train cdec_seed$seed --variant CDec --p 0.2 --seeds $seed --out $out/cdec_seed$seed.safetensors
  done
  for variant in FEnc LEnc FDec LDec CEncCDec; do
    lower="$(echo "$variant" | tr '[:upper:]' '[:lower:]')"
    train "$lower" --variant "$variant" --p 0.2 --seeds 0 --out "$out/$lower.safetensors"
  done
  for seed in 3 4; do
    train ensemble_m$seed --variant none --seeds $seed --out $out/ensemble_m$seed.safetensors
  done
  finish
  echo "trained: $(ls $out/*.safetensors | tr '\n' ' ')"
fi
