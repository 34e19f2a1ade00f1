#!/usr/bin/env bash
# How reports/h100/ was made: run on the GPU machine from the project root, after
#   bash ../shared/device/prepare.sh        (here, once per checkout)
#   source .gl/env.sh                       (there, first)
# Usage: reports/h100/reproduce.sh PART OUT
#   PART = thesis   the thesis's grids on scenes/dragon_plane.toml (Tables 4.1-4.4, 4.6, 5.1)
#   PART = versus   cvcts-vs-csm on dragon_plane, box_plane and sphere_plane
#   PART = all      both, most important first (cvcts-vs-csm on the default scene, the thesis's
#                   grids, then the other scenes); rerun it to continue after a time limit
#   PART = tests    pytest -m "gl or gpu" on the GPU (the NVIDIA check of the GL code)
#   PART = perf     issue 8's grid (voxelization variants, clears, reuse, skips; CSM beside) and
#                   the vertices experiment on the compute voxelizer, then a table of pass times
#   PART = smoke    one small frame on each compute path (G-buffer, voxelizer, depth pass, the
#                   skips), to see in seconds that the driver compiles and runs them
# Sweeps are resumable: records already in OUT/sweeps/*/records.jsonl are skipped, so a run cut
# off by a time limit continues where it stopped. Everything is timed by the thesis's protocol
# (110 frames, first 10 dropped, 3 repetitions) and scored against Embree on the same pixels.
set -uo pipefail
part=${1:?PART}
out=${2:?OUT}
mkdir -p "$out/sweeps"
export CVCTS_CACHE_DIR=${CVCTS_CACHE_DIR:-/tmp/cvcts-cache}
python3 -m cvcts_eval info --json > "$out/gl_info.json"
nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm,temperature.gpu \
  --format=csv > "$out/nvidia_smi.csv" 2>/dev/null || true
sweep() {   # sweep SCENE GRID [NAME [ARGS...]]
  local name=${3:-$(basename "$1" .toml)-$2}
  python3 -m cvcts_eval sweep "$1" --grid "$2" --out "$out/sweeps/$name" --images first \
    "${@:4}" 2>&1 | tail -n 3
}
table() {   # table FOLDER...: the pass times of every ok record, short
  python3 - "$@" <<'PY'
import json, sys
from pathlib import Path
cols = ["total_draw_gpu_ms", "voxelization_ms", "shadow_map_ms", "deferred_rendering_ms",
        "cone_tracing_ms", "shading_ms"]
print("method point".ljust(72) + "".join(c.replace("_ms", "")[:12].rjust(13) for c in cols) + "   IoU")
for folder in sys.argv[1:]:
    for line in (Path(folder) / "records.jsonl").read_text().splitlines():
        r = json.loads(line)
        if r.get("status") != "ok":
            continue
        cells = "".join(("%13.3f" % r[f"{c}_mean"]) if r.get(f"{c}_mean") is not None
                        else " " * 13 for c in cols)
        print(f"{r['method']} {r.get('point') or ''}"[:72].ljust(72) + cells
              + "  %.3f" % r["metric.iou"])
PY
}
thesis() {
  for grid in thesis-defaults thesis-count thesis-resolution thesis-size thesis-texture-size \
              thesis-vertices; do
    sweep scenes/dragon_plane.toml "$grid"
  done
}
versus() {
  for scene in "$@"; do
    sweep "scenes/$scene.toml" cvcts-vs-csm
  done
}
case $part in
  thesis) thesis ;;
  versus) versus dragon_plane box_plane sphere_plane ;;
  all) versus dragon_plane; thesis; versus box_plane sphere_plane ;;
  perf)
    # timing only: no voxel truth (CPU work that would spend the lease)
    sweep scenes/dragon_plane.toml perf "" --no-voxel-truth
    sweep scenes/dragon_plane.toml thesis-vertices dragon_plane-thesis-vertices-compute \
      --no-voxel-truth \
      --set cvcts.voxelization=compute --set cvcts.clear=written --set render.gbuffer=compute
    table "$out/sweeps/dragon_plane-perf" "$out/sweeps/dragon_plane-thesis-vertices-compute" ;;
  smoke)
    # r8 at 512^3 for the written clear (the bricks default clears by compute over its table); the bricks
    # lines take the automatic capacity (131072 slots overflow on the dragon at 2048^3)
    for args in "--method cvcts --set render.gbuffer=compute --set cvcts.voxelization=compute --set cvcts.voxel_format=r8 --set cvcts.cascade_resolution=512 --set cvcts.clear=written" \
                "--method cvcts --set cvcts.voxelization=msaa --set cvcts.cone_trace_shader=fragment" \
                "--method csm --set render.gbuffer=compute --set csm.depth_pass=compute" \
                "--method cvcts --set cvcts.voxel_format=r1 --set cvcts.cascade_resolution=1024" \
                "--method cvcts --set cvcts.voxel_format=bricks --set cvcts.cascade_resolution=2048 --set cvcts.voxelization=compute" \
                "--method cvcts --set cvcts.voxel_format=bricks --set cvcts.cascade_resolution=2048 --set cvcts.tracer=dda"; do
      # shellcheck disable=SC2086
      python3 -m cvcts_eval render scenes/dragon_plane.toml --out "$out/smoke" --quiet \
        --set render.width=160 --set render.height=160 --set timing.frames=3 $args \
        >/dev/null 2>"$out/smoke.err" && echo "ok     $args" || echo "FAILED $args: $(tail -n 1 "$out/smoke.err")"
    done ;;
  tests)
    python3 -m pytest -m "gl or gpu" -q -p no:cacheprovider 2>&1 | tail -n 25 ;;
  *) echo "unknown part $part"; exit 2 ;;
esac
