#!/usr/bin/env bash
# One device call of issue 21, inside a lease's limits: run the STEPs in order, each under what is
# left of BUDGET_S seconds, with everything written to /tmp/w, tarred into $OUT/part.tar.gz when
# the script exits (a device call brings back at most 8 files; a step cut off by its timeout still
# leaves its records). Run on the GPU machine from a copy of the project's root, after
#   source .gl/env.sh && export PYTHONPATH=/tmp/site:$PWD CVCTS_GIT_REVISION=<rev>
# Usage: reports/h100/lease.sh BUDGET_S STEP...
#   smoke            reports/h100/reproduce.sh smoke (one small frame on each compute path)
#   pytest           pytest -m "gl or gpu" (at most 330 s)
#   vs:SCENE         the cvcts-vs-csm grid on scenes/SCENE.toml
#   moon:SCENE       the moonshot grid on scenes/SCENE.toml
#   surface:SCENE    the surface grid (issue 26 part 3a: the bricks' surface bounds) on it
#   core | perf      reports/h100/perf_core.toml | the perf grid, on dragon_plane
# Sweeps skip the voxel truth (CPU work that would spend the lease). A table of every sweep's
# records prints last.
set -uo pipefail
budget=${1:?BUDGET_S}; shift
start=$(date +%s)
W=/tmp/w; mkdir -p $W/sweeps
export CVCTS_CACHE_DIR=/tmp/cvcts-cache
left() { echo $(( budget - ($(date +%s) - start) )); }
pack() { tar -czf "$OUT/part.tar.gz" -C $W . 2>/dev/null; ls -la "$OUT"; }
trap pack EXIT
sw() {  # sw NAME SCENE GRID ARGS...
  local name=$1 scene=$2 grid=$3; shift 3
  local t; t=$(left); [ "$t" -gt 20 ] || { echo "skip $name (no time)"; return; }
  echo "== sweep $name ($t s left)"
  timeout $((t - 10)) python3 -m cvcts_eval sweep "$scene" --grid "$grid" --out "$W/sweeps/$name" \
     --images first --no-voxel-truth --quiet "$@" > "$W/sweeps/$name.log" 2>&1
  echo "rc $? $(tail -n 2 "$W/sweeps/$name.log" | tr '\n' ' ')"
}
nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm,temperature.gpu --format=csv \
  | tee $W/nvidia_smi.csv
python3 -m cvcts_eval info --json > $W/gl_info.json 2>&1
for step in "$@"; do
  case $step in
    smoke) echo "== smoke"; timeout 150 bash reports/h100/reproduce.sh smoke $W 2>&1 | tee $W/smoke.txt ;;
    pytest) t=$(left); t=$(( t < 330 ? t : 330 )); echo "== pytest ($t s)"
       timeout $t python3 -m pytest -m "gl or gpu" -q -p no:cacheprovider --junitxml=$W/junit.xml \
         --durations=15 --maxfail=40 > $W/pytest.txt 2>&1; echo "rc $?"
       grep -E "^(FAILED|ERROR)" $W/pytest.txt | head -40; tail -n 3 $W/pytest.txt ;;
    vs:*) s=${step#vs:}; sw "$s-cvcts-vs-csm" "scenes/$s.toml" cvcts-vs-csm ;;
    moon:*) s=${step#moon:}; sw "$s-moonshot" "scenes/$s.toml" moonshot ;;
    surface:*) s=${step#surface:}; sw "$s-surface" "scenes/$s.toml" surface ;;
    core) sw dragon_plane-perf-core scenes/dragon_plane.toml reports/h100/perf_core.toml ;;
    perf) sw dragon_plane-perf scenes/dragon_plane.toml perf ;;
    *) echo "unknown step $step" ;;
  esac
done
echo "== table"
for f in $W/sweeps/*/records.jsonl; do
  [ -e "$f" ] || continue
  python3 - "$f" <<'PY'
import json, sys
rows = [json.loads(line) for line in open(sys.argv[1])]
ok = [r for r in rows if r.get("status") == "ok"]
print(sys.argv[1].split("/")[-2], len(rows), "records,", len(ok), "ok")
for r in ok[:60]:
    t = r.get("total_draw_gpu_ms_mean")
    print(" %-6s %-70s %8s ms  IoU %.3f" % (r["method"], (r.get("point") or "(defaults)")[:70],
          "%.3f" % t if t is not None else "-", r.get("metric.iou", float("nan"))))
for r in rows:
    if r.get("status") != "ok":
        print(" FAILED", r["method"], (r.get("point") or "")[:60], str(r.get("error"))[:150])
PY
done
