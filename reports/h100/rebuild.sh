#!/usr/bin/env bash
# Rebuild a GPU run's report from its committed records (here, no GPU needed), from the project
# root: reports/h100/rebuild.sh [FOLDER]   (default reports/h100; reports/h100_2026-12-13_5b674f4
# for the earlier run)
# The gallery's images are git-ignored under sweeps/*/images/: a record whose folder is missing
# gets it back from the report's own copy (report/gallery/<record id>/) first, so a rebuild keeps
# the gallery; a record with neither is reported by the report as a missing image folder.
set -euo pipefail
here=${1:-reports/h100}
python3 - "$here" <<'PY'
import json, shutil, sys
from pathlib import Path

here = Path(sys.argv[1])
restored = 0
for records in sorted(here.glob("sweeps/*/records.jsonl")):
    for line in records.read_text().splitlines():
        row = json.loads(line)
        rid = str(row.get("record_id", ""))
        if not row.get("images_dir") or not rid:
            continue
        target = records.parent / "images" / rid
        source = here / "report" / "gallery" / rid
        if not target.is_dir() and source.is_dir():
            shutil.copytree(source, target)
            restored += 1
print(f"restored {restored} image folders from the report's gallery")
PY
python3 -m cvcts_eval report "$here"/sweeps/* --out "$here/report"
