#!/usr/bin/env bash
# One device call: pytest -m "gl or gpu" at this revision (PYTEST_S=0: none), then the bricks' surface bounds'
# voxelization timed (thesis protocol, bench) on dragon_plane and box_plane with 55450a6's
# walk (4eee1e4: a run of one brick's voxels gathered in registers) and with 46d562b's (one
# merge per voxel), on the same machine. Run from the project's root on the GPU machine after
#   source .gl/env.sh && export PYTHONPATH=/tmp/site:$PWD CVCTS_GIT_REVISION=<rev>
# with reports/h100/old_walk_46d562b/ holding 46d562b's two shader files, written before the
# call from a checkout of 55450a6 (the copy on the GPU machine has no .git):
#   mkdir -p reports/h100/old_walk_46d562b && for f in voxelize_comp.glsl include/brick_surface.glsl;
#   do git show 46d562b:shaders/$f > reports/h100/old_walk_46d562b/$(basename $f); done
# (Since 80580d5 the shaders are 46d562b's again: the gather bought nothing.)
set -uo pipefail
W=$OUT; export CVCTS_CACHE_DIR=/tmp/cvcts-cache
nvidia-smi --query-gpu=name,driver_version,clocks.sm --format=csv | tee $W/nvidia_smi.csv
if [ "${PYTEST_S:-200}" -gt 0 ]; then   # PYTEST_S=0: no pytest
  timeout ${PYTEST_S:-200} python3 -m pytest -m "gl or gpu" -q -p no:cacheprovider --maxfail=40 \
    > $W/pytest.txt 2>&1; echo "pytest rc $?"; grep -E "^(FAILED|ERROR)" $W/pytest.txt | head
  tail -n 2 $W/pytest.txt
fi
P="--set cvcts.tracer=dda --set cvcts.voxelization=compute --set cvcts.surface=planes"
P="$P --set cvcts.start_bias_voxels=0.5 --set cvcts.surface_start=true"
bench() {  # bench LABEL
  for s in dragon_plane box_plane; do
    timeout 100 python3 -m cvcts_eval bench scenes/$s.toml --out $W/$1-$s --quiet $P \
      > $W/$1-$s.log 2>&1; echo "$1 $s rc $?"
  done
}
bench new
cp reports/h100/old_walk_46d562b/voxelize_comp.glsl shaders/voxelize_comp.glsl
cp reports/h100/old_walk_46d562b/brick_surface.glsl shaders/include/brick_surface.glsl
bench old
python3 - $W <<'PY'
import json, sys, glob, os
for f in sorted(glob.glob(sys.argv[1] + "/*/records.jsonl")):
    for line in open(f):
        r = json.loads(line)
        print("%-22s vox %.3f (p95 %.3f) trace %.3f total %.3f ms" % (os.path.basename(os.path.dirname(f)),
              r["voxelization_ms_mean"], r["voxelization_ms_p95"], r["cone_tracing_ms_mean"],
              r["total_draw_gpu_ms_mean"]))
PY
