"""The ``cvcts-eval`` command. Thin: parse, call one function per subcommand, map errors.

Every :class:`~cvcts_eval.errors.CvctsError` becomes ``error: FILE: KEY: reason`` on stderr and
exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tomllib
from collections.abc import Sequence

from . import __version__
from .config import check_soft_rays
from .config.limits import add_reference_options
from .errors import CvctsError, one_line
from .methods import SUBJECT, method_label, method_names, method_section
from .methods.cvcts.voxel_format import SPARSE_FORMATS, slot_bytes
from .report.command import add_report_parser
from .sweep.command import add_sweep_parser

# Each command's engine is imported inside its ``_cmd_*`` function, on purpose: building the
# parser loads only the settings and the registry (milliseconds), so ``--help`` and a refused
# argument answer at once, and a command loads only what it runs (GL, Embree and scipy take
# about 0.9 s together).

__all__ = ["main", "build_parser"]


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene setting, validated like the file "
                        f"(e.g. --set {method_section(SUBJECT)}.cascade_resolution=256; "
                        "objects.0.color=[1,0,0]); repeatable")


def _scene_command(sub, name: str, help: str, description: str) -> argparse.ArgumentParser:
    """A subcommand that takes SCENE, --out DIR, --set and --quiet."""
    p = sub.add_parser(name, help=help, description=description)
    p.add_argument("file", metavar="SCENE", help="scene file (.toml)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder (created; files are swapped in only when all are ready)")
    _add_set(p)
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cvcts-eval",
        description="Cascaded Voxel Cone-Traced Shadows testbed: render, time and check scenes.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("info", help="show the OpenGL renderer, version, limits and extensions",
                       description="Create the GL context and report what the driver offers.")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_info)

    scene = sub.add_parser("scene", help="scene file tools",
                           description="Scene file tools.")
    scene_sub = scene.add_subparsers(dest="scene_command", metavar="SUBCOMMAND", required=True)
    p = scene_sub.add_parser("check", help="validate a scene file and summarize it",
                             description="Validate a scene file (loading its meshes) and summarize "
                                         "its geometry, cascades and memory. Needs no GL.")
    p.add_argument("file", metavar="FILE", help="scene file (.toml)")
    _add_set(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_cmd_scene_check)

    _add_method_commands(sub)
    _add_suite_commands(sub)
    add_sweep_parser(sub)
    add_report_parser(sub)
    return parser


def _add_method_commands(sub) -> None:
    """``render``, ``compare`` and ``bench``: the commands that run the shadow methods."""
    subject = method_label(SUBJECT)
    labels = ", ".join(method_label(m) for m in method_names())
    every = " and ".join(method_label(m) for m in method_names())
    p = _scene_command(sub, "render", f"render a scene with {subject} and write its buffers and "
                                      "timings",
                       f"Render a scene with {subject} (or --method): G-buffer, voxel cascades, "
                       "cone-traced shadows, per-pass GPU timings, a run record. Outputs are "
                       "written whole or not at all.")
    p.add_argument("--method", choices=method_names(), default=SUBJECT,
                   help=f"the shadow technique to render (default: {SUBJECT})")
    p.set_defaults(func=_cmd_render)

    p = _scene_command(sub, "compare", f"score {every} against Embree ray-traced shadows",
                       f"Render the scene with every shadow method ({labels}), trace Embree "
                       "shadow rays from the same G-buffer points, and write the buffers, "
                       "metrics.json and diff images. Outputs are written whole or not at all.")
    add_reference_options(p, f"do not trace {subject}'s voxel truth (Embree through its own "
                             "voxels, which splits its error into the voxels' part and the "
                             "tracer's)")
    p.set_defaults(func=_cmd_compare)

    p = _scene_command(sub, "bench", f"time {subject} settings by the thesis's protocol",
                       "Render each combination of the sweeps by the thesis's protocol (110 frames, "
                       "first 10 dropped, 3 repeats) and append run records to DIR/records.jsonl; "
                       "DIR/records.csv and DIR/summary.csv are derived from the whole file. "
                       "Timings from software renderers are recorded but marked meaningless.")
    p.add_argument("--sweep", dest="sweeps", action="append", default=[],
                   metavar="SECTION.KEY=V1,V2,...",
                   help="values to try for one setting; several --sweep give their product "
                        "(at most 1,000 settings)")
    p.add_argument("--method", choices=method_names(), default=SUBJECT,
                   help=f"the shadow technique to time (default: {SUBJECT})")
    p.add_argument("--scene-protocol", action="store_true",
                   help="use the scene's [timing] section instead of the thesis's protocol")
    p.set_defaults(func=_cmd_bench)


def _add_suite_commands(sub) -> None:
    """``stress`` and ``scaling``: the suites over many scenes or folders."""
    p = sub.add_parser("stress", help="the numerical stress suite: scale, far origin, sun "
                                      "elevation, thin walls, cascade seams, camera path",
                       description="Render each stress case with every shadow method, score "
                                   "every frame against Embree and write DIR/stress.json, a "
                                   "figure a case and DIR/index.md (written whole or not at all). Small by default "
                                   "(96 x 96, 128^3 voxels: llvmpipe's size).")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--case", dest="cases", action="append", default=[], metavar="NAME",
                   help="one case (repeatable; default: all): scale, far-origin, elevation, "
                        "thin-wall, seams, camera-path")
    p.add_argument("--full", action="store_true",
                   help="the scenes' own size and the methods' defaults (a GPU's job)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_stress)

    p = sub.add_parser("scaling", help="how sweeps scaled over GPUs, from their folders",
                       description="From sweep folders made with --executor dask --gpus N (one "
                                   "folder a GPU count; the first one-GPU folder is the "
                                   "baseline, a second one its repeat): points per hour, "
                                   "scaling efficiency, time to the first record, per-point "
                                   "timings against the baseline and the Embree references. "
                                   "Writes DIR/scaling.json, scaling.png and index.md.")
    p.add_argument("folders", nargs="+", metavar="FOLDER", help="sweep folders")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.set_defaults(func=_cmd_scaling)


def _cmd_info(args) -> int:
    from .gl.context import gl_info

    info = gl_info()
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"renderer              {info['renderer']}")
    print(f"vendor                {info['vendor']}")
    print(f"version               {info['version']}")
    print(f"GL_MAX_3D_TEXTURE_SIZE {info['max_3d_texture_size']}")
    device = info["device_index"]
    print(f"EGL device            {'default' if device is None else device}"
          f"  (CVCTS_GL_DEVICE picks one)")
    print(f"software renderer     {'yes (timings are meaningless)' if info['software_renderer'] else 'no'}")
    for name, present in info["extensions"].items():
        print(f"  {'+' if present else '-'} {name}")
    return 0


def _cmd_scene_check(args) -> int:
    from .scene import load_scene
    from .summary import scene_summary

    summary = scene_summary(load_scene(args.file, args.overrides))
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"scene      {summary['name']}  ({summary['file']})")
    print(f"geometry   {summary['triangles']:,} triangles, {summary['vertices']:,} vertices, "
          f"{len(summary['objects'])} objects")
    lo, hi = summary["bounds"]
    print("bounds     [" + ", ".join(f"{c:.4g}" for c in lo) + "] .. ["
          + ", ".join(f"{c:.4g}" for c in hi) + "]")
    print(f"render     {summary['render']['width']}x{summary['render']['height']}")
    print("cascade       side   res   voxel        centre                       memory")
    for c in summary["cascades"]:
        centre = ", ".join(f"{v:.6g}" for v in c["center"])
        print(f"  {c['label']:<10} {c['size']:6g} {c['resolution']:5d}  {c['voxel_size']:<11.6g} "
              f"[{centre}]{'':4} {c['memory_bytes'] / (1 << 20):g} MB")
    cv = summary[method_section(SUBJECT)]
    if cv["voxel_format"] in SPARSE_FORMATS:
        planes = cv.get("surface") == "planes"
        store = (f"sparse bricks, {summary['brick_capacity']:,} slots of {slot_bytes(planes)} "
                 "bytes a cascade"
                 + (", the surface bounds' 16 included" if planes else ""))
    else:
        store = f"{cv['voxel_format']}, resolution^3 voxels a cascade, as the thesis counts"
    print(f"memory     {summary['memory_bytes_total'] / (1 << 20):g} MB in total (theoretical: "
          f"{store})")
    return 0


def _cmd_render(args) -> int:
    from .render import render_to_folder
    from .scene import load_scene

    scene = load_scene(args.file, args.overrides)
    record = render_to_folder(scene, args.out, method=args.method, progress=not args.quiet)
    if not args.quiet:
        print(f"wrote {args.out}: {', '.join(record['outputs'])}")
    return 0


def _cmd_compare(args) -> int:
    from .compare import compare_to_folder
    from .render import software_estimate
    from .scene import load_scene

    check_soft_rays(args.soft_rays)
    scene = load_scene(args.file, args.overrides)
    if not args.quiet:
        line = software_estimate(scene, method_names(), voxel_truth=args.voxel_truth)
        if line:
            print(line, flush=True)
    result = compare_to_folder(scene, args.out, soft_rays=args.soft_rays, progress=not args.quiet,
                               voxel_truth=args.voxel_truth)
    if not args.quiet:
        print(format_metrics(result["metrics"]))
        print(f"wrote {args.out}: {', '.join(result['outputs'])}")
    return 0


def format_metrics(metrics: dict) -> str:
    columns = {"mismatch": "mismatch", "false_shadow": "false shadow", "false_lit": "false lit",
               "iou": "IoU", "mismatch_away_from_edges": "off-edge mism.",
               "boundary_mean_px": "edge mean px", "boundary_p95_px": "edge p95 px",
               "boundary_signed_mean_voxels": "edge signed vx", "ssim": "SSIM"}
    keys = tuple(columns)
    lines = [f"{'method':<8}" + "".join(f"{h:>15}" for h in columns.values())]
    for method in method_names():
        m = metrics.get(method, {})
        if m.get("applies") is False:
            lines.append(f"{method:<8} does not apply: {m['reason']}")
            continue
        lines.append(f"{method:<8}" + "".join(
            f"{m[k]:>15.4f}" if isinstance(m.get(k), float) else f"{'-':>15}" for k in keys))
    ref = metrics.get("reference", {})
    if ref.get("rays_per_second"):
        lines.append(f"embree: {ref['rays']:,} rays at {ref['rays_per_second'] / 1e6:.1f} M rays/s; "
                     f"G-buffer agrees on {ref['gbuffer_check'].get('agree_fraction', 0):.2%}")
    return "\n".join(lines)


def _cmd_bench(args) -> int:
    from .bench import format_table, run_bench

    records = run_bench(args.file, args.out, overrides=args.overrides, sweeps=args.sweeps,
                        thesis_protocol=not args.scene_protocol, progress=not args.quiet,
                        method=args.method)
    print(f"renderer: {records[0]['gl_renderer']}" if records else "no settings")
    print(format_table(records))
    return 0


def _cmd_stress(args) -> int:
    from .stress import headlines, run_stress

    rows = run_stress(args.out, args.cases, full=args.full, progress=not args.quiet)
    for line in headlines(rows):
        print(line)
    print(f"wrote {args.out}/index.md ({len(rows)} rows)")
    return 0


def _cmd_scaling(args) -> int:
    from .scaling import run_scaling

    for r in run_scaling(args.folders, args.out):
        print(f"{r['workers']} GPU{'s' if r['workers'] != 1 else ' '} {r['role']:<8} "
              f"{r['points']:>5} points {r['seconds']:>8.0f} s  "
              + (f"{r['points_per_hour']:.1f} points/hour" if r['points_per_hour'] else "-")
              + (f", efficiency {r['efficiency']:.3f}" if r['efficiency'] is not None else ""))
    print(f"wrote {args.out}/index.md")
    return 0


def error_line(exc: BaseException) -> tuple[str, int]:
    """The one line (without ``error: ``) and the exit status for ``exc``, an error that
    reached the command line.

    A :class:`CvctsError` says where and why itself (2, or 3 for a result check). An OS error
    (a file that cannot be read or written, a full disk) names its file; a TOML or JSON error, a
    value nested too deeply, an allocation too large and a refused network connection are
    input problems too: exit status 2. Anything else is a fault of this tool: exit status 1, one
    line naming it, and the traceback only with ``CVCTS_TRACEBACK=1``.
    """
    if isinstance(exc, CvctsError):
        return str(exc), exc.exit_status
    if isinstance(exc, OSError):
        where = exc.filename if exc.filename is not None else "-"
        other = f" -> {exc.filename2}" if getattr(exc, "filename2", None) else ""
        reason = exc.strerror or one_line(exc) or type(exc).__name__
        return one_line(f"{where}{other}: -: {reason}"), 2
    if isinstance(exc, (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError)):
        return one_line(f"-: -: {type(exc).__name__}: {exc}"), 2
    if isinstance(exc, RecursionError):
        return "-: -: an input is nested too deeply to read", 2
    if isinstance(exc, MemoryError):
        return "-: -: out of memory (an input or a setting asks for more than this machine has)", 2
    return one_line(f"internal error: {type(exc).__name__}: {exc} (this is a fault of "
                     f"cvcts-eval; run with CVCTS_TRACEBACK=1 for the traceback)"), 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; every failure is one line on stderr (see :func:`error_line`)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        out = getattr(args, "out", None)
        if out is not None and not str(out).strip():
            # "" would be the current directory: never write there by accident
            raise CvctsError("--out", "-", "is empty: name the output folder")
        return args.func(args)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:   # the edge: one line, never a traceback for a user
        if os.environ.get("CVCTS_TRACEBACK") and not isinstance(exc, CvctsError):
            raise
        line, status = error_line(exc)
        print(f"error: {line}", file=sys.stderr)
        return status
