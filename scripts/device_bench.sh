#!/usr/bin/env bash
# One measurement of bayesdepth on a machine with an NVIDIA GPU, against PyTorch on CUDA
# (issue 14). It expects a prebuilt release binary at target/release/bayesdepth and Python
# with PyTorch (CUDA) installed, and builds nothing. Everything it writes goes under OUT:
#   info.txt/json            the adapter, its profile and every conv's geometry
#   bd_SIZE_m1.{txt,json}    `bayesdepth bench --synthetic paper` at SIZE, M = 1, --profile
#   bd_SIZE_VARIANT_mM.*     the same for CEnc and CDec at M = 32, at the batch (MC samples per
#                            dispatch) the device picks
#   torch_SIZE_bB_VARIANT.*  weights_tools/bench_torch.py --device cuda, batch 1 and 32
#   bd_SIZE_tile_T_*         the tiled path's register tiles against each other (TILES, default
#                            4x4 8x8): M = 1 and CEnc at M = 32, the first size only
#   summary.json, table.txt  all of it in one file and one table
#   bash scripts/device_bench.sh OUT [DEB_DIR]
# DEB_DIR: optional Debian packages (libvulkan1 and friends) unpacked under OUT/sysroot and
# put on LD_LIBRARY_PATH, for a machine without Vulkan's loader. Where no Vulkan ICD is found
# in the usual places, the NVIDIA driver's nvidia_icd.json is named through VK_DRIVER_FILES.
# For a dry run on another machine: TORCH_DEVICE=cpu SIZES=192x256 MC_PASSES=4 RUNS=2.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:?usage: bash scripts/device_bench.sh OUT [DEB_DIR]}"
debs="${2:-}"
torch_device="${TORCH_DEVICE:-cuda}"
sizes="${SIZES:-192x256 480x640}"
mc="${MC_PASSES:-32}"
runs="${RUNS:-5}"
tiles="${TILES:-4x4 8x8}"
python="${PYTHON:-python3}"
bd="$PWD/target/release/bayesdepth"
[ -x "$bd" ] || { echo "device_bench: no release binary at $bd (cargo build --release first)" >&2; exit 1; }
mkdir -p "$out"
out="$(cd "$out" && pwd)"

# Caches and byte-code stay inside OUT.
export XDG_CACHE_HOME="$out/cache" __GL_SHADER_DISK_CACHE_PATH="$out/cache/nv" PYTHONDONTWRITEBYTECODE=1
mkdir -p "$out/cache/nv"
if [ -n "$debs" ]; then
  for f in "$debs"/*.deb; do dpkg -x "$f" "$out/sysroot"; done
  export LD_LIBRARY_PATH="$out/sysroot/usr/lib/x86_64-linux-gnu:$out/sysroot/usr/lib:${LD_LIBRARY_PATH:-}"
fi
if [ -z "${VK_DRIVER_FILES:-}${VK_ICD_FILENAMES:-}" ]; then
  found=""
  for d in /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
    if ls "$d"/*.json >/dev/null 2>&1; then found=yes; fi
  done
  if [ -z "$found" ]; then
    for f in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/share/vulkan/icd.d/nvidia_icd.json; do
      if [ -f "$f" ]; then export VK_DRIVER_FILES="$f"; break; fi
    done
  fi
fi

"$bd" info --json "$out/info.json" 2>"$out/info.err" | tee "$out/info.txt"
for size in $sizes; do
  "$bd" bench --synthetic paper --size "$size" --passes 1 --runs "$runs" --profile \
    --json "$out/bd_${size}_m1.json" 2>>"$out/bench.err" | tee "$out/bd_${size}_m1.txt"
  for variant in CEnc CDec; do
    "$bd" bench --synthetic paper --variant "$variant" --size "$size" --passes "$mc" --runs "$runs" \
      --json "$out/bd_${size}_${variant}_m${mc}.json" 2>>"$out/bench.err" | tee "$out/bd_${size}_${variant}_m${mc}.txt"
  done
  for batch in 1 "$mc"; do
    for variant in CEnc CDec; do
      if [ "$batch" = 1 ] && [ "$variant" = CDec ]; then continue; fi
      "$python" weights_tools/bench_torch.py --device "$torch_device" --widths paper --size "$size" \
        --variant "$variant" --batch "$batch" --runs "$runs" --json "$out/torch_${size}_b${batch}_${variant}.json" \
        | tee "$out/torch_${size}_b${batch}_${variant}.txt"
    done
  done
done

# The register tile (RegisterTile): the device's choice against the others, one after the
# other at the first size (a GPU adapter runs the tiled path; elsewhere the tile is unused).
first="${sizes%% *}"
for tile in $tiles; do
  BAYESDEPTH_REGISTER_TILE="$tile" "$bd" bench --synthetic paper --size "$first" --passes 1 --runs "$runs" \
    --json "$out/bd_${first}_tile_${tile}_m1.json" 2>>"$out/bench.err" | tee "$out/bd_${first}_tile_${tile}_m1.txt"
  BAYESDEPTH_REGISTER_TILE="$tile" "$bd" bench --synthetic paper --variant CEnc --size "$first" --passes "$mc" \
    --runs "$runs" --json "$out/bd_${first}_tile_${tile}_CEnc_m${mc}.json" 2>>"$out/bench.err" \
    | tee "$out/bd_${first}_tile_${tile}_CEnc_m${mc}.txt"
done

"$python" - "$out" "$mc" "$tiles" $sizes <<'PY'
import glob, json, os, sys
out, mc, tiles, sizes = sys.argv[1], sys.argv[2], sys.argv[3].split(), sys.argv[4:]
load = lambda p: json.load(open(p)) if os.path.exists(p) else None
info = load(f"{out}/info.json")
rows, summary = [], {"info": info, "sizes": {}}
for size in sizes:
    one = load(f"{out}/bd_{size}_m1.json")
    entry = {"bayesdepth_m1": one}
    rows.append((size, "bayesdepth, one pass (M = 1)", one["pass"]["median_s"]))
    t1 = load(f"{out}/torch_{size}_b1_CEnc.json")
    entry["torch_b1"] = t1
    rows.append((size, f"{t1['framework']}, batch 1", t1["median_s"]))
    for variant in ("CEnc", "CDec"):
        m = load(f"{out}/bd_{size}_{variant}_m{mc}.json")
        t = load(f"{out}/torch_{size}_b{mc}_{variant}.json")
        entry[f"bayesdepth_{variant}_m{mc}"] = m
        entry[f"torch_{variant}_b{mc}"] = t
        pred = next(p for p in m["predictions"] if p["passes"] == int(mc))
        rows.append((size, f"bayesdepth {variant}, M = {mc}, batch {m.get('batch', 1)}", pred["median_s"]))
        rows.append((size, f"{t['framework']} {variant}, batch {mc}", t["median_s"]))
    summary["sizes"][size] = entry
for tile in tiles:
    size = sizes[0]
    one = load(f"{out}/bd_{size}_tile_{tile}_m1.json")
    m = load(f"{out}/bd_{size}_tile_{tile}_CEnc_m{mc}.json")
    summary.setdefault("register_tiles", {})[tile] = {"m1": one, f"CEnc_m{mc}": m}
    rows.append((size, f"bayesdepth, register tile {tile}, one pass", one["pass"]["median_s"]))
    pred = next(p for p in m["predictions"] if p["passes"] == int(mc))
    rows.append((size, f"bayesdepth CEnc, register tile {tile}, M = {mc}", pred["median_s"]))
json.dump(summary, open(f"{out}/summary.json", "w"), indent=1)
adapter = info["adapter"] if info else "?"
with open(f"{out}/table.txt", "w") as f:
    f.write(f"adapter: {adapter}\n")
    for size, what, s in rows:
        f.write(f"{size:>8}  {what:<60} {s * 1e3:10.2f} ms\n")
print(open(f"{out}/table.txt").read(), end="")
PY
