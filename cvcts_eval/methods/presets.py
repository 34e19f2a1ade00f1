"""``[render] preset``: where the defaults of each method's speed settings come from.

"optimized": the fastest correct path (the settings dataclasses' defaults); "thesis": the
thesis's passes on the raster pipeline with no work skipped (and the compute clear:
glClearTexImage's cost on datacenter GPUs is a driver artefact, not the method's). A key the
scene or ``--set`` gives wins over its preset; each method's module lists what its presets set
(``PRESETS``), and :data:`RENDER_PRESETS` what they set of the shared ``[render]`` section.

A leaf: the scene settings (:mod:`cvcts_eval.config`) and the registry both read it.
"""

from __future__ import annotations

__all__ = ["PRESETS", "GBUFFER_KINDS", "DEFAULT_GBUFFER", "RENDER_DEFAULTS", "RENDER_PRESETS",
           "render_path"]

#: The presets, the default first.
PRESETS = ("optimized", "thesis")
#: ``[render] gbuffer``: the shared G-buffer pass on the raster pipeline (``shaders/gbuffer.glsl``)
#: or as a compute visibility buffer (``shaders/gbuffer_comp.glsl``).
GBUFFER_KINDS = ("raster", "compute")
#: ``[render] gbuffer`` when neither the scene nor its preset gives it.
DEFAULT_GBUFFER = "raster"
#: The ``[render]`` defaults of the keys some preset sets (``RenderConfig``'s own).
RENDER_DEFAULTS = {"gbuffer": DEFAULT_GBUFFER}
#: What each preset gives the ``[render]`` keys the scene lacks (as the methods' ``PRESETS``).
RENDER_PRESETS = {"optimized": {}, "thesis": {"gbuffer": "raster"}}


def render_path(preset: str) -> dict:
    """The shared ``[render]`` keys some preset sets, as ``preset`` resolves them (the shared
    G-buffer is on every method's path): ``{"render.<key>": value}``."""
    keys = sorted({k for table in RENDER_PRESETS.values() for k in table})
    table = RENDER_PRESETS.get(preset, {})
    return {f"render.{k}": table.get(k, RENDER_DEFAULTS[k]) for k in keys}
