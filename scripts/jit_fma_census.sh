#!/usr/bin/env bash
# What lavapipe's JIT makes of our fma() calls: runs one demo-model pass and the FMA probe
# (`bayesdepth bench --passes 1 --runs 1 --probe`) with GALLIVM_DEBUG=asm and the shader cache
# off, then counts, per compiled compute shader (each `cs_variant:` section) with more than 20
# of them, the fused multiply-adds (vfmadd*), the plain multiplies (vmulps) and the indirect
# calls (`callq *`: Mesa 25 runs every texture load and store as a call into a function of its
# own, where storage-buffer loads and stores are inline). Mesa's release builds print the
# assembly from 25 on (22.3's print nothing, and the script says so). Point VK_ICD_FILENAMES
# at another Mesa's ICD file to look at that one, BIN at another build (default: the work
# tree's, built first).
#   VK_ICD_FILENAMES=/path/to/lvp_icd.json [BIN=target/ab/...] bash scripts/jit_fma_census.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${BIN:-target/release/bayesdepth}"
[ -n "${BIN:-}" ] || cargo build --release --quiet
out="$(mktemp)"
GALLIVM_DEBUG=asm MESA_SHADER_CACHE_DISABLE=1 "$bin" bench --passes 1 --runs 1 \
  --probe >"$out" 2>&1
echo "driver: $("$bin" info 2>/dev/null | sed -n 's/^driver: *//p')"
grep -m1 '^fma probe' "$out" || true
if ! grep -q 'cs_variant:' "$out"; then
  echo "this Mesa printed no assembly (GALLIVM_DEBUG=asm needs a debug build before Mesa 25)"
  exit 0
fi
awk '/cs_variant:/{v++} /vfmadd/{f[v]++} /vmulps/{m[v]++} /vblendvps/{b[v]++} /callq\t\*/{c[v]++}
  END{for(i=1;i<=v;i++) if(f[i]+m[i]>20)
    printf "shader %2d: %5d vfmadd, %5d vmulps, %5d vblendvps, %4d indirect calls\n", i, f[i], m[i], b[i], c[i]}' "$out"
rm -f "$out"
