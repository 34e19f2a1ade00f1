#!/usr/bin/env bash
# Issue 11: the cvcts-vs-csm sweep on 1, 2, 4 and 8 GPUs of one host, one Dask worker a GPU.
# Run on the GPU host from the project root (after `source .gl/env.sh` there):
#   bash reports/multi_gpu/reproduce.sh OUT [SCENE...]
# Default scenes: dragon_plane (the default scene), box_plane, sphere_plane; full size, thesis
# protocol; GRID=... picks another grid than cvcts-vs-csm (a device session's 30 minutes do not
# hold the whole grid five times: the sweeps resume where they stopped). Steps:
#   1. the Embree references are traced once, before any GPU point (cvcts-eval compare of each
#      scene at each cone aperture of the grid fills CVCTS_CACHE_DIR; the times are in
#      OUT/warm/references.log), so no GPU count pays for them; each record says whether its
#      worker traced its reference or read it from the cache (reference.hard_traced);
#   2. the sweep on 1 GPU (the baseline), on 1 GPU again (the repeat: the run-to-run noise),
#      then on every larger count nvidia-smi lists (2, 4, 8), each into OUT/gpus-N;
#   3. a 2-GPU run into OUT/kill with one worker killed after the first record: it must end with
#      every point exactly once (python check at the end);
#   4. cvcts-eval scaling over the folders into OUT/report.
# Every sweep is resumable: rerunning the script after a time limit continues each folder.
set -uo pipefail
out=${1:?OUT}
shift
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=(dragon_plane box_plane sphere_plane)
paths=()
for s in "${scenes[@]}"; do paths+=("scenes/$s.toml"); done
export CVCTS_CACHE_DIR=${CVCTS_CACHE_DIR:-$out/cache}
mkdir -p "$out/warm"
nvidia-smi --query-gpu=index,name,driver_version,pci.bus_id --format=csv > "$out/nvidia_smi.csv"
gpus=$(nvidia-smi -L | wc -l)
# the soft reference's cone is the point's cone_aperture_deg: warm every aperture of the grid
for s in "${scenes[@]}"; do
  for aperture in 0.5 1.0 2.0 3.0; do
    start=$SECONDS
    python3 -m cvcts_eval compare "scenes/$s.toml" --out "$out/warm/$s-$aperture" --quiet \
      --set cvcts.cone_aperture_deg=$aperture > "$out/warm/$s-$aperture.log" 2>&1
    echo "references of $s at $aperture deg: $((SECONDS - start)) s (traced, or found in" \
      "$CVCTS_CACHE_DIR)" | tee -a "$out/warm/references.log"
  done
done
sweep() {   # sweep N FOLDER
  python3 -m cvcts_eval sweep "${paths[@]}" --grid "${GRID:-cvcts-vs-csm}" --out "$out/$2" --images none \
    --executor dask --gpus "$1" --quiet 2>&1 | tail -n 2
}
sweep 1 gpus-1
sweep 1 gpus-1-repeat
folders=("$out/gpus-1" "$out/gpus-1-repeat")
for n in 2 4 8; do
  [ "$n" -le "$gpus" ] || continue
  sweep "$n" "gpus-$n"
  folders+=("$out/gpus-$n")
done
if [ "$gpus" -ge 2 ] && [ ! -e "$out/kill/records.jsonl" ]; then
  sweep 2 kill &
  driver=$!
  until [ -s "$out/kill/records.jsonl" ] || ! kill -0 "$driver" 2>/dev/null; do sleep 1; done
  # the first worker of this sweep, as the driver recorded it before any point ran
  victim=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))[0]['pid'])" \
    "$out/kill/workers.json")
  kill -9 "$victim" && echo "killed worker process $victim (EGL device 0)"
  wait "$driver"
  python3 - "$out/kill/records.jsonl" "$out/kill/sweep_runs.jsonl" <<'PY' || kill_failed=1
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
(run,) = [json.loads(l) for l in open(sys.argv[2])]
ids = [r["record_id"] for r in rows]
bad = len(ids) != len(set(ids)) or len(rows) != run["points"] or any(
    r["status"] != "ok" for r in rows)
print(f"kill test: {len(rows)} records of {run['points']} points, {len(set(ids))} distinct, "
      f"{sum(r['status'] != 'ok' for r in rows)} not ok: {'FAILED' if bad else 'passed'}")
sys.exit(1 if bad else 0)
PY
fi
python3 -m cvcts_eval scaling "${folders[@]}" --out "$out/report"
exit "${kill_failed:-0}"
