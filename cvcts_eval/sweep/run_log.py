"""What a sweep reports: its :class:`SweepSummary` (the line it prints, the failures, a dry run's
plan), :class:`SweepInterrupted` for Ctrl-C, and the line each run that measured something
appends to ``DIR/sweep_runs.jsonl`` (:func:`log_run`; what ``cvcts-eval scaling`` reads)."""

from __future__ import annotations

import datetime
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from .. import files
from ..errors import CvctsError
from .folder import CSV_FILE, OWN_FILES, RECORDS_FILE, RUNS_FILE
from .grid import Grid

__all__ = ["SweepSummary", "SweepInterrupted", "log_run", "DEVICE_KEYS"]

#: What the run log keeps of each Dask worker's device report.
DEVICE_KEYS = ("address", "host", "device_index", "device_uuid", "renderer", "pid")


@dataclass
class SweepSummary:
    points: int = 0
    done: int = 0
    skipped: int = 0
    failed: int = 0
    records: Path = Path(RECORDS_FILE)
    csv: Path = Path(CSV_FILE)
    dry_run: bool = False
    interrupted: bool = False
    repaired_bytes: int = 0
    #: (point label, one-line error) of every point that failed in this invocation
    failures: list[tuple[str, str]] = field(default_factory=list)
    #: a dry run's plan: ("run" | "skip" | "refused", point label) per point
    plan: list[tuple[str, str]] = field(default_factory=list)
    seconds: float = 0.0
    #: time.monotonic() when the sweep started
    started: float = 0.0
    #: seconds from the start of the sweep to its first record written (None: none written)
    first_record_seconds: float | None = None
    #: the Dask workers' devices (:func:`cvcts_eval.sweep.cluster.worker_device` reports), if any
    devices: list[dict] = field(default_factory=list)
    #: the GL renderers the records written in this invocation name (``gl_renderer``)
    renderers: set[str] = field(default_factory=set)

    def line(self) -> str:
        if self.dry_run:
            return (f"{self.points} points: {self.points - self.skipped - self.failed} to run, "
                    f"{self.skipped} skipped (already in records), {self.failed} refused at "
                    f"validation; dry run, nothing written")
        return (f"{self.points} points: {self.done} done, {self.skipped} skipped (already in "
                f"records), {self.failed} failed; records: {self.records}")

    def __str__(self) -> str:
        return self.line()


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep: what was finished is written; ``summary`` says how far it got."""

    def __init__(self, summary: SweepSummary):
        super().__init__(summary.line())
        self.summary = summary


def log_run(out: Path, summary: SweepSummary, *, executor: str, gpus: int | None,
            grid: Grid) -> None:
    """Append this run's line to ``out/sweep_runs.jsonl`` (one ``write`` of one whole line)."""
    line = {"utc_time": datetime.datetime.now(datetime.timezone.utc).isoformat(
                timespec="seconds"),
            "grid": grid.name, "executor": executor, "gpus": gpus,
            "workers": len(summary.devices) or gpus or 1, "points": summary.points,
            "done": summary.done, "failed": summary.failed, "skipped": summary.skipped,
            "seconds": summary.seconds, "first_record_seconds": summary.first_record_seconds,
            "interrupted": summary.interrupted,
            "renderers": sorted(summary.renderers),
            "devices": [{k: d.get(k) for k in DEVICE_KEYS} for d in summary.devices]}
    data = (json.dumps(line, separators=(",", ":")) + "\n").encode("utf-8")
    fd = files.open_append(out / RUNS_FILE, what=f"sweep's {OWN_FILES[RUNS_FILE]}")
    try:
        files.write_all(fd, data)
    except OSError as exc:
        raise CvctsError(out / RUNS_FILE, "-", f"cannot write the sweep's run log: "
                                               f"{files.os_reason(exc)}") from None
    finally:
        os.close(fd)
