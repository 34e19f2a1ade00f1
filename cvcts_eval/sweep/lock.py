"""One driver a sweep folder: an exclusive flock on ``DIR/.sweep.lock``, taken without waiting.

The lock is :class:`cvcts_eval.files.folder_lock` on the folder's lock file
(:data:`~cvcts_eval.sweep.folder.LOCK_FILE`, which sweeps of every version take) with
``wait=False``: a second driver of one folder is refused at once (both would run the same points).
"""

from __future__ import annotations

from pathlib import Path

from ..files import folder_lock
from .folder import LOCK_FILE

__all__ = ["sweep_lock"]


def sweep_lock(folder: Path) -> folder_lock:
    """One driver per sweep folder: the held lock is one :class:`ConfigError`."""
    return folder_lock(folder, name=LOCK_FILE, wait=False, what="sweep's lock file",
                       busy="another sweep is writing records in this folder (its .sweep.lock "
                            "is held)")
