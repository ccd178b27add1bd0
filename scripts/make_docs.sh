#!/usr/bin/env bash
# Regenerates the committed results under docs/: the paper's comparison in miniature on the
# synthetic test split (eval tables, plots, metrics against M and N, the comparison table
# docs/eval/table.txt with its verdicts), the ICP tables and the out-of-distribution test
# (docs/eval/ood.*), with the shipped models and models/comparison/, and checks the demo
# model against its two targets (docs/eval/targets.txt).
# Needs data/synth-test and data/synth-train (weights_tools/synthetic.py).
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
} | awk 'NR == 1 || !/^Model/' | tee docs/eval/shipped.txt
# Metrics against M (the paper's Fig. 4) on the first 80 test frames.
$bd eval --data data/synth-test --model models/demo_cenc.safetensors --name CEnc --passes 1,2,4,8,16,32 --limit 80 --json docs/eval/cenc_vs_m.json --plots docs/eval/cenc_vs_m | tee docs/eval/cenc_vs_m.txt
$bd eval --data data/synth-test --model models/cdec.safetensors --name CDec --passes 1,2,4,8,16,32 --limit 80 --json docs/eval/cdec_vs_m.json --plots docs/eval/cdec_vs_m | tee docs/eval/cdec_vs_m.txt
# MC dropout with 16 passes; the ensemble with one pass per member.
$bd icp --data data/synth-test --model models/demo_cenc.safetensors --passes 16 --json docs/icp/demo_cenc.json | tee docs/icp/demo_cenc.txt
$bd icp --data data/synth-test --model models/ensemble.safetensors --passes 1 --json docs/icp/ensemble.json | tee docs/icp/ensemble.txt
$bd icp --data data/synth-test --model models/ensemble.safetensors --passes 1 --oracle --json docs/icp/oracle.json | tee docs/icp/oracle.txt
# Seed spread: CEnc and CDec trained with seeds 1 and 2 as well (models/comparison/, by
# scripts/train_models.sh comparison) beside the shipped seed 0.
mkdir -p docs/eval/seeds
for v in cenc cdec; do
  for s in 1 2; do
    $bd eval --data data/synth-test --model models/comparison/${v}_seed$s.safetensors --passes 32 \
      --json docs/eval/seeds/${v}_seed$s.json > docs/eval/seeds/${v}_seed$s.txt
  done
done
"$python" weights_tools/seed_spread.py --out docs/eval/seed_spread.txt \
  CEnc=docs/eval/cenc.json,docs/eval/seeds/cenc_seed1.json,docs/eval/seeds/cenc_seed2.json \
  CDec=docs/eval/cdec.json,docs/eval/seeds/cdec_seed1.json,docs/eval/seeds/cdec_seed2.json

# The comparison: every other dropout placement (models/comparison/, by
# scripts/train_models.sh comparison) at M = 32, and the ensemble of 1 to 5 members (the
# shipped 3 and members 4 and 5).
variants=(FEnc LEnc FDec LDec CEncCDec)
mkdir -p docs/eval/variants docs/eval/vs_m docs/eval/ensemble_n data/memory
for v in "${variants[@]}"; do
  f="$(echo "$v" | tr '[:upper:]' '[:lower:]')"
  $bd eval --data data/synth-test --model models/comparison/$f.safetensors --name $v --passes 32 \
    --json docs/eval/variants/$f.json --plots docs/eval/variants/$f > docs/eval/variants/$f.txt
  $bd eval --data data/synth-test --model models/comparison/$f.safetensors --name $v --passes 1,2,4,8,16,32 \
    --limit 80 --json docs/eval/vs_m/$f.json > docs/eval/vs_m/$f.txt
done
ensemble=(--model models/ensemble.safetensors --model models/comparison/ensemble_m3.safetensors
  --model models/comparison/ensemble_m4.safetensors)
for n in 1 2 3 4 5; do
  $bd eval --data data/synth-test "${ensemble[@]}" --members $n --name Ensemble --passes 1 \
    --json docs/eval/ensemble_n/n$n.json > docs/eval/ensemble_n/n$n.txt
done
$bd compare --out docs/eval/variants_vs_m.png CEnc=docs/eval/cenc_vs_m.json CDec=docs/eval/cdec_vs_m.json \
  $(for v in "${variants[@]}"; do f="$(echo "$v" | tr '[:upper:]' '[:lower:]')"; echo "$v=docs/eval/vs_m/$f.json"; done) \
  | tee docs/eval/variants_vs_m.txt
$bd compare --against members --out docs/eval/ensemble_vs_n.png \
  Ensemble="$(echo docs/eval/ensemble_n/n{1,2,3,4,5}.json | tr ' ' ',')" | tee docs/eval/ensemble_vs_n.txt
# GPU memory at the paper's widths (192x256, one sample per dispatch), from synthetic weights of
# each variant; the ensemble holds 5 members. data/memory/ keeps bench's whole output.
for v in CEnc "${variants[@]}" CDec; do
  $bd bench --synthetic paper --variant $v --passes 1 --runs 1 --batch 1 \
    --json data/memory/$(echo "$v" | tr '[:upper:]' '[:lower:]').json > /dev/null
done
$bd bench --synthetic paper --variant none --members 5 --passes 1 --runs 1 --batch 1 \
  --json data/memory/ensemble.json > /dev/null
"$python" weights_tools/comparison_table.py --out docs/eval/table.txt --verdicts docs/eval/verdicts.txt \
  CEnc=docs/eval/cenc.json,docs/eval/seeds/cenc_seed1.json,docs/eval/seeds/cenc_seed2.json@data/memory/cenc.json \
  FEnc=docs/eval/variants/fenc.json@data/memory/fenc.json \
  LEnc=docs/eval/variants/lenc.json@data/memory/lenc.json \
  CDec=docs/eval/cdec.json,docs/eval/seeds/cdec_seed1.json,docs/eval/seeds/cdec_seed2.json@data/memory/cdec.json \
  FDec=docs/eval/variants/fdec.json@data/memory/fdec.json \
  LDec=docs/eval/variants/ldec.json@data/memory/ldec.json \
  CEncCDec=docs/eval/variants/cenccdec.json@data/memory/cenccdec.json \
  Ensemble=docs/eval/ensemble_n/n5.json@data/memory/ensemble.json

# Out of distribution (the paper's Fig. 3): unfamiliar objects against the same frames
# without them (weights_tools/synthetic.py --split ood).
[ -d data/synth-ood ] || "$python" weights_tools/synthetic.py --out data/synth-ood --split ood
"$python" weights_tools/ood_report.py --data data/synth-ood --bayesdepth $bd --out docs/eval/ood --figure CEnc \
  --model CEnc=models/demo_cenc.safetensors@32 --model CDec=models/cdec.safetensors@32 \
  --model Ensemble=models/ensemble.safetensors@1 \
  --model CEnc-s1=models/comparison/cenc_seed1.safetensors@32 \
  --model CEnc-s2=models/comparison/cenc_seed2.safetensors@32 \
  --model CDec-s1=models/comparison/cdec_seed1.safetensors@32 \
  --model CDec-s2=models/comparison/cdec_seed2.safetensors@32 \
  $(for v in "${variants[@]}"; do f="$(echo "$v" | tr '[:upper:]' '[:lower:]')"; echo "--model $v=models/comparison/$f.safetensors@32"; done) \
  --model Ensemble5=models/ensemble.safetensors,models/comparison/ensemble_m3.safetensors,models/comparison/ensemble_m4.safetensors@1

# The demo model's targets: Abs Rel at most half the constant predictor's, and
# Spearman(|error|, sigma) above 0.3 (exit status 1 when either is missed).
"$python" - <<'PY' | tee docs/eval/targets.txt
import json, sys
d = json.load(open("docs/eval/cenc.json"))
row, base = d["rows"][0], d["constant_baseline"]
abs_rel, base_rel = row["depth"]["abs_rel"], base["metrics"]["abs_rel"]
rho = row["uncertainty"]["spearman_error_sigma"]
ok_rel, ok_rho = abs_rel <= 0.5 * base_rel, rho > 0.3
print(f"demo model, M = {row['passes']}, {row['images']} test frames:")
print(f"  abs_rel {abs_rel:.4f} <= 0.5 x constant {base['depth_m']:.3f} m ({base_rel:.4f}) = {0.5 * base_rel:.4f}: {'met' if ok_rel else 'MISSED'}")
print(f"  Spearman(|error|, sigma) {rho:.3f} > 0.3: {'met' if ok_rho else 'MISSED'}")
sys.exit(0 if ok_rel and ok_rho else 1)
PY
