"""Images of the comparison: diff maps of a shadow buffer against the reference, their legend, and
side-by-side panels. matplotlib through :class:`matplotlib.figure.Figure` and the Agg canvas only
(no pyplot, so no global figure state). No GL.

Colours are from the Okabe-Ito palette (distinct under the common colour-vision deficiencies):
the two agreements are neutral greys so that the two errors, vermillion and blue, stand out; and
the two errors differ in hue and lightness.
"""

from __future__ import annotations

import functools
import html
import io
from pathlib import Path

import numpy as np
from PIL import Image

__all__ = ["write_png", "samples_image", "distance_image", "shadow_image", "DIFF_LEGEND", "DIFF_DESCRIPTIONS", "diff_image", "soft_diff_image", "legend_html", "save_diff_legend",
           "side_by_side", "pyplot", "save_figure"]

#: name -> RGB of each class of :func:`diff_image`, in legend order.
DIFF_LEGEND: dict[str, tuple[int, int, int]] = {
    "both lit": (225, 225, 225),
    "both shadowed": (96, 96, 96),
    "false shadow": (213, 94, 0),     # Okabe-Ito vermillion
    "false lit": (0, 114, 178),       # Okabe-Ito blue
    "not evaluated": (0, 0, 0),
}

#: name -> one-line meaning, for legends.
DIFF_DESCRIPTIONS: dict[str, str] = {
    "both lit": "method and reference lit",
    "both shadowed": "method and reference shadowed",
    "false shadow": "method shadowed where the reference is lit",
    "false lit": "method lit where the reference is shadowed (light leak)",
    "not evaluated": "no geometry, or facing away from the light",
}


def write_png(path, rgb: np.ndarray) -> None:
    """An (H, W, 3) uint8 image as PNG (row 0 at the top)."""
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(path)


def samples_image(samples: np.ndarray) -> np.ndarray:
    """RGB = samples in cascades 1-3, scaled by a common 99th percentile (thesis Figure 5.1)."""
    rgb = samples[..., :3]
    scale = np.percentile(rgb[rgb > 0], 99) if np.any(rgb > 0) else 1.0
    return (np.clip(rgb / scale, 0, 1) * 255).round().astype(np.uint8)


def distance_image(distance: np.ndarray, max_distance: float) -> np.ndarray:
    """Ray distance travelled before stopping, viridis (thesis Figure 5.2); black: no geometry."""
    from matplotlib import colormaps   # matplotlib loads late on purpose (heavy; see pyplot)

    t = np.clip(np.nan_to_num(distance, nan=0.0) / max_distance, 0, 1)
    rgb = (colormaps["viridis"](t)[..., :3] * 255).round().astype(np.uint8)
    rgb[np.isnan(distance)] = 0
    return rgb


def shadow_image(shadow: np.ndarray) -> np.ndarray:
    """A shadow buffer (0 lit .. 1 shadowed, NaN no geometry) as grey: white lit, black shadowed,
    blue where there is no geometry."""
    s = np.asarray(shadow, np.float64)
    grey = np.round((1.0 - np.clip(np.nan_to_num(s, nan=0.0), 0, 1)) * 255).astype(np.uint8)
    rgb = np.repeat(grey[..., None], 3, axis=-1)
    rgb[np.isnan(s)] = (40, 60, 110)
    return rgb


def diff_image(shadow_method, shadow_reference, evaluated, threshold: float = 0.5) -> np.ndarray:
    """Colour each pixel by how the method's shadow mask agrees with the reference.

    Parameters
    ----------
    shadow_method : (H, W) float array
        0 lit .. 1 shadowed (NaN where there is no geometry); shadowed where ``> threshold``.
    shadow_reference : (H, W) uint8 or bool array
        Nonzero where occluded.
    evaluated : (H, W) bool array
        The pixels compared (see :func:`cvcts_eval.metrics.evaluated_mask`); others are drawn in
        ``DIFF_LEGEND["not evaluated"]``.
    threshold : float

    Returns
    -------
    (H, W, 3) uint8
        RGB, row 0 = top, colours of :data:`DIFF_LEGEND`.
    """
    s = np.asarray(shadow_method, dtype=np.float64)
    r = np.asarray(shadow_reference) > 0
    e = np.asarray(evaluated, dtype=bool)
    if s.ndim != 2 or r.shape != s.shape or e.shape != s.shape:
        raise ValueError(f"shadow_method {s.shape}, shadow_reference {r.shape} and evaluated "
                         f"{e.shape} must be equal (H, W) shapes")
    with np.errstate(invalid="ignore"):
        m = s > float(threshold)
    out = np.empty(s.shape + (3,), dtype=np.uint8)
    out[...] = DIFF_LEGEND["not evaluated"]
    out[e & ~m & ~r] = DIFF_LEGEND["both lit"]
    out[e & m & r] = DIFF_LEGEND["both shadowed"]
    out[e & m & ~r] = DIFF_LEGEND["false shadow"]
    out[e & ~m & r] = DIFF_LEGEND["false lit"]
    return out


def soft_diff_image(shadow_method, soft_reference, evaluated) -> np.ndarray:
    """The unthresholded shadow against the soft reference: white where they agree, toward
    vermillion where the method is darker (more of the light occluded) and toward blue where it
    is lighter (the colours of :data:`DIFF_LEGEND`'s false shadow and false lit), by the square
    root of the difference (a difference of 0.25 is half-way); black where not evaluated or the
    reference has no value.

    shadow_method, soft_reference : (H, W) float, 0 lit .. 1 shadowed (NaN: no geometry);
    evaluated : (H, W) bool. Returns (H, W, 3) uint8.
    """
    s = np.asarray(shadow_method, np.float64)
    r = np.asarray(soft_reference, np.float64)
    e = np.asarray(evaluated, bool) & np.isfinite(s) & np.isfinite(r)
    if s.ndim != 2 or r.shape != s.shape or e.shape != s.shape:
        raise ValueError(f"shadow_method {s.shape}, soft_reference {r.shape} and evaluated "
                         f"{e.shape} must be equal (H, W) shapes")
    d = np.clip(np.where(e, s - r, 0.0), -1.0, 1.0)
    t = np.sqrt(np.abs(d))[..., None]
    hue = np.where((d > 0)[..., None], DIFF_LEGEND["false shadow"], DIFF_LEGEND["false lit"])
    out = np.round(255.0 * (1.0 - t) + hue * t).astype(np.uint8)
    out[~e] = DIFF_LEGEND["not evaluated"]
    return out


def legend_html() -> str:
    """An HTML ``<ul>`` of the diff colours, with swatches and meanings (inline styles only)."""
    items = []
    for name, (r, g, b) in DIFF_LEGEND.items():
        items.append(
            f'<li><span style="display:inline-block;width:1em;height:1em;'
            f'background:rgb({r},{g},{b});border:1px solid #444;vertical-align:middle"></span> '
            f"<b>{html.escape(name)}</b>: {html.escape(DIFF_DESCRIPTIONS[name])}</li>")
    return '<ul class="diff-legend" style="list-style:none;padding-left:0">\n' \
        + "\n".join(items) + "\n</ul>"


def pyplot():
    """matplotlib's pyplot on the Agg backend (the figures' entry; the image helpers below load
    only the matplotlib parts they draw with)."""
    # matplotlib loads late on purpose: it is heavy, and only drawing a figure needs it
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(draw, path) -> None:
    """``draw(pyplot)`` returns a figure; lay it out, save it as PNG at ``path``, close it."""
    plt = pyplot()
    fig = draw(plt)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _new_figure(width_in: float, height_in: float, dpi: float):
    # matplotlib loads late on purpose (heavy; see pyplot)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def save_diff_legend(path, *, dpi: float = 100) -> Path:
    """Write a small PNG legend of :data:`DIFF_LEGEND` to ``path``; returns the path. The
    legend is drawn once a process and size (matplotlib takes about 0.3 s; every point of a
    sweep writes one)."""
    path = Path(path)
    path.write_bytes(_diff_legend_png(float(dpi)))
    return path


@functools.lru_cache(maxsize=4)
def _diff_legend_png(dpi: float) -> bytes:
    from matplotlib.patches import Patch   # matplotlib loads late on purpose (see pyplot)

    fig = _new_figure(4.8, 0.32 * len(DIFF_LEGEND) + 0.2, dpi)
    handles = [Patch(facecolor=np.array(rgb) / 255.0, edgecolor="#444444",
                     label=f"{name}: {DIFF_DESCRIPTIONS[name]}")
               for name, rgb in DIFF_LEGEND.items()]
    fig.legend(handles=handles, loc="center left", frameon=False, fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight", pad_inches=0.05)
    return buf.getvalue()


def side_by_side(images: dict, path, *, columns: int | None = None, dpi: float = 100,
                 title: str | None = None) -> Path:
    """Write one PNG of labelled panels, e.g. ``{"CVCTS": a, "CSM": b, "Embree": c, ...}``.

    Parameters
    ----------
    images : dict of str -> array
        Label -> image: (H, W, 3) or (H, W, 4) uint8 or float in [0, 1], or (H, W) grey (uint8, or
        float in [0, 1]; NaN shows as the background). Panels keep the dict's order, and each is
        drawn at its native resolution (nearest-neighbour), one image pixel per PNG pixel at
        ``dpi``.
    path : str or Path
        The PNG to write.
    columns : int, optional
        Panels per row (default: all in one row).
    title : str, optional
        A figure title.

    Returns
    -------
    Path
    """
    if not images:
        raise ValueError("side_by_side needs at least one image")
    arrays = {}
    for label, image in images.items():
        a = np.asarray(image)
        if not (a.ndim == 2 or (a.ndim == 3 and a.shape[-1] in (3, 4))) or a.size == 0:
            raise ValueError(f"image {label!r} must be (H, W), (H, W, 3) or (H, W, 4), got {a.shape}")
        arrays[str(label)] = a
    n = len(arrays)
    cols = n if columns is None else max(1, min(int(columns), n))
    rows = -(-n // cols)
    h = max(a.shape[0] for a in arrays.values())
    w = max(a.shape[1] for a in arrays.values())
    label_in, title_in, gap_in = 0.3, (0.4 if title else 0.0), 0.08
    panel_w, panel_h = w / dpi + gap_in, h / dpi + label_in + gap_in
    total_w, total_h = cols * panel_w + gap_in, rows * panel_h + title_in + gap_in
    fig = _new_figure(total_w, total_h, dpi)
    fig.set_facecolor("white")
    if title:
        fig.suptitle(title, fontsize=10)
    for k, (label, a) in enumerate(arrays.items()):
        row, col = divmod(k, cols)
        left = (gap_in + col * panel_w) / total_w
        bottom = (total_h - title_in - (row + 1) * panel_h) / total_h
        ax = fig.add_axes((left, bottom, (w / dpi) / total_w, (h / dpi) / total_h))
        if a.ndim == 2:
            vmax = 255 if a.dtype == np.uint8 else 1.0
            ax.imshow(a, cmap="gray", vmin=0, vmax=vmax, interpolation="nearest")
        else:
            if a.dtype != np.uint8:
                a = np.clip(np.nan_to_num(np.asarray(a, dtype=np.float64)), 0.0, 1.0)
            ax.imshow(a, interpolation="nearest")
        ax.set_title(label, fontsize=9, pad=3)
        ax.set_axis_off()
    path = Path(path)
    fig.savefig(path, format="png", dpi=dpi)
    return path
