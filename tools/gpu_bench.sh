#!/usr/bin/env bash
# The bench's three scenes at 1920×1080 on an NVIDIA GPU: our presets through Blender's `gpu`
# module (EGL, no display) against Mitsuba's cuda_ad_rgb, equal-FLIP and equal-relMSE
# speed-ups in gpu_bench_out/bench.md (docs/testing.md, "The GPU bench").
#
#   bash tools/gpu_bench.sh [--out DIR] [--res WxH] [--allow-cpu]
#
# Needs the project's virtual environment (`make venv`: bpy and mitsuba from requirements.txt).
# Refuses to run on a machine without an NVIDIA card unless --allow-cpu (a smoke test of the
# script itself, at a small --res).
set -euo pipefail
cd "$(dirname "$0")/.."
out=gpu_bench_out res=1920x1080 allow_cpu=0
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out=$2; shift 2 ;;
    --res) res=$2; shift 2 ;;
    --allow-cpu) allow_cpu=1; shift ;;
    *) echo "gpu_bench.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
py=.venv/bin/python
[ -x "$py" ] || { echo "gpu_bench.sh: no .venv here; run 'make venv' first" >&2; exit 2; }
if command -v nvidia-smi > /dev/null 2>&1 && nvidia-smi -L > /dev/null 2>&1; then
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
  # Blender's gpu module picks NVIDIA's EGL through libglvnd; Mesa's would be llvmpipe
  export __EGL_VENDOR_LIBRARY_FILENAMES=${__EGL_VENDOR_LIBRARY_FILENAMES:-/usr/share/glvnd/egl_vendor.d/10_nvidia.json}
elif [ "$allow_cpu" = 1 ]; then
  echo "gpu_bench.sh: no NVIDIA GPU; running on the CPU (--allow-cpu), the figures are not a GPU's"
else
  echo "gpu_bench.sh: no NVIDIA GPU here (nvidia-smi -L failed); --allow-cpu runs it anyway" >&2
  exit 2
fi
start=$(date +%s)
"$py" tools/bench.py --config gpu --res "$res" --scenes demo,sphere,floor_low \
  --skip-cycles --skip-eevee --skip-scaling --skip-viewport --out "$out"
echo "gpu_bench.sh: $(( $(date +%s) - start )) s; table: $out/bench.md"
# the GPU that drew our frames, as Blender's gpu module named it, must be the NVIDIA card
"$py" - "$out/bench.json" "$allow_cpu" <<'PY'
import json, sys
meta = json.load(open(sys.argv[1]))["meta"]
print(f"gpu: {meta['gpu']}; mitsuba: {meta['mitsuba_variant']}")
if sys.argv[2] != "1" and "nvidia" not in (meta["gpu"] or "").lower():
    sys.exit("gpu_bench.sh: Blender's gpu module did not run on the NVIDIA card: " + str(meta["gpu"]))
PY
