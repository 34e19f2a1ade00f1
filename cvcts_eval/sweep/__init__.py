"""``cvcts-eval sweep``: grids of points, each timed and scored, recorded resumably.

A *grid file* (TOML) names the points; :func:`run_sweep` measures every point of every scene once
and appends one :class:`~cvcts_eval.records.RunRecord` row per point to ``DIR/records.jsonl``::

    name = "cvcts-vs-csm"                # required: recorded in every row (column ``grid``)
    description = "..."                  # optional
    thesis_experiment = "cascade_count"  # optional: which thesis table the grid reproduces
    protocol = "thesis"                  # optional: "thesis" (default), "quick" or "scene"
    methods = ["cvcts", "csm"]           # optional: default every method table and preset
    [cvcts]                  # the points of method cvcts: the product of these lists
    cascade_resolution = [128, 256, 512] # bare keys are keys of the method's own section
    cone_aperture_deg = [1.0, 3.0]
    "render.width" = [128, 256]          # a quoted dotted key sweeps another section's key
    [csm]                    # an empty table is one point at the scene's settings
    [fixed]                  # overrides applied to every point, as --set would
    "render.height" = 256    # (a key swept by a method table cannot also be fixed)
    [presets.thesis_main]    # one named point (column ``point_name``); its method by ``method``
    method = "cvcts"
    cascade_resolution = 512

A method may also have several product tables (``[[cvcts]]`` ... ``[[cvcts]]``): its points are
the union of their products. A vector setting is swept with a list of lists
(``"light.direction" = [[0, 1, 0], [1, 1, 0]]``).

Overrides are applied in this order: the timing protocol (``thesis``: 110 frames of which the
first 10 are dropped, 3 repetitions; ``quick``, or ``--quick``: 2 frames timed after 1
dropped, 1 repetition; ``scene``: none, the scene's own ``[timing]``), then ``[fixed]``, then
``--set``, then the point's own values (a preset may override [fixed]; ``--set`` may not fix a
swept key).

Rules a rerun relies on:

- every point is validated (no GL) before anything runs: a grid or scene file that is wrong
  (unknown keys, wrong types, a [fixed] value out of range) stops the sweep with one line; a
  point whose *value* is refused (a memory budget, a range) becomes a ``failed`` row and the
  sweep goes on;
- a point is identified by its record id (a hash of the scene's content, the method and every
  resolved setting, see :func:`cvcts_eval.records.point_key`; not the grid: points with equal
  settings are measured once per folder, whoever asks); a rerun skips points already recorded as
  ``ok`` or ``not_applicable`` and retries ``failed`` ones (a refusal at validation is written
  again only when its error changes);
- only the driver writes records: each finished point is one whole line, written by one
  ``os.write`` on an ``O_APPEND`` descriptor and fsynced; a partial last line left by a kill is
  cut off before the next append; ``records.csv`` is rebuilt from the whole ``records.jsonl``
  after every run (one row per record id, see :func:`cvcts_eval.records.latest_rows`).
- each run that measured something appends one line to ``sweep_runs.jsonl``: its wall time, its
  points, its time to the first record, the executor, the GL renderers its records name and the
  Dask workers' GL devices (what ``cvcts-eval scaling`` reads).

Limits, checked before anything is expanded, read or written (a dry run included):

- a sweep has at most :data:`MAX_POINTS` (10,000) points, all its scenes together, counted from
  the lengths of the grid's lists (the product of each method table's lists, plus the presets,
  times the scenes); a larger grid is refused with its count;
- a grid file is a regular file of at most 1 MiB (:data:`cvcts_eval.files.LIMITS`);
- ``--out`` is claimed first (:func:`cvcts_eval.files.claim_output`): a folder that is or holds a
  scene, a mesh or the grid, the current directory, a folder this tool did not make, or another
  command's folder is refused; the folder's own files (:data:`OWN_FILES`) must be regular files
  (no link, FIFO or directory in their place), and ``images/`` a folder of its own;
- ``--scheduler`` is an address (``tcp://host:port``, ``host:port``, ``tls://``, ``inproc://``);
  connecting and the scheduler's first answer must come within Dask's
  ``distributed.comm.timeouts.connect`` (30 s unless configured, e.g.
  ``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT=10s``), else one line, and a folder this call
  made is removed again.

The package, top to bottom (each module imports only those below it):

- :mod:`~cvcts_eval.sweep.command`: the ``sweep`` subcommand's arguments and output;
- :mod:`~cvcts_eval.sweep.run`: the driver, :func:`run_sweep`;
- :mod:`~cvcts_eval.sweep.executors`: in this process or on Dask, each finished point recorded;
- :mod:`~cvcts_eval.sweep.cluster`: the Dask cluster (``--scheduler``, ``--gpus``) and its
  workers' GL devices;
- :mod:`~cvcts_eval.sweep.lock`, :mod:`~cvcts_eval.sweep.run_log`: one driver a folder; the
  summary and ``sweep_runs.jsonl``;
- :mod:`~cvcts_eval.sweep.folder`: the folder's own files and what ``--out`` may not hold;
- :mod:`~cvcts_eval.sweep.plan`: planned points, validated, merged, and what a rerun skips;
- :mod:`~cvcts_eval.sweep.grid`: grid files, the protocols and :data:`MAX_POINTS`.
"""

from __future__ import annotations

from ..lazy import lazy_exports

#: name -> the module of this package that defines it, imported when the name is first asked
#: for (see :mod:`cvcts_eval.lazy`: the command line builds its parser from ``.command`` without
#: loading the engines).
_EXPORTS = {
    "check_scheduler_address": "cluster",
    "connect_timeout": "cluster",
    "add_sweep_parser": "command",
    "LOCK_FILE": "folder",
    "OWN_FILES": "folder",
    "RUNS_FILE": "folder",
    "WORKERS_FILE": "folder",
    "MAX_POINTS": "grid",
    "EXECUTORS": "grid",
    "IMAGE_CHOICES": "grid",
    "IMAGES_DIR": "folder",
    "PROTOCOLS": "grid",
    "QUICK_PROTOCOL": "grid",
    "THESIS_EXPERIMENTS": "grid",
    "THESIS_PROTOCOL": "grid",
    "Grid": "grid",
    "Preset": "grid",
    "Product": "grid",
    "check_point_count": "grid",
    "load_grid": "grid",
    "parse_grid": "grid",
    "shipped_grids": "grid",
    "toml_value": "grid",
    "PlannedPoint": "plan",
    "expand_points": "plan",
    "prepare_points": "plan",
    "run_sweep": "run",
    "SweepInterrupted": "run_log",
    "SweepSummary": "run_log",
}
__all__ = ["Grid", "Preset", "Product", "PlannedPoint", "SweepSummary", "SweepInterrupted",
           "THESIS_PROTOCOL", "QUICK_PROTOCOL", "PROTOCOLS", "THESIS_EXPERIMENTS",
           "shipped_grids", "load_grid", "parse_grid", "toml_value", "check_point_count",
           "expand_points", "prepare_points", "run_sweep", "MAX_POINTS", "OWN_FILES",
           "LOCK_FILE", "RUNS_FILE", "WORKERS_FILE", "check_scheduler_address",
           "connect_timeout", "add_sweep_parser"]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
