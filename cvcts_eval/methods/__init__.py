"""The shadow methods: the registry (:mod:`.registry`), the :class:`ShadowMethod` protocol
(:mod:`.protocol`), the render presets (:mod:`.presets`), and one package a method
(``cvcts/``, ``csm/``: settings, math, passes).

A frame is one G-buffer, shared, then each method reads it and writes its shadow buffer.
Commands, sweeps, the regression suite and the report find methods here and name none of them.
This package's own modules import no method and no ``config``: the scene loader
(:mod:`cvcts_eval.config.loader`) sits above them and asks the registry for each parser.
"""

from __future__ import annotations

from .protocol import ShadowMethod
from .registry import (BASELINE, REGISTRY, SUBJECT, applies, default_point, method_class,
                       method_label, method_module, method_names, method_section, path_settings,
                       preset_keys, scaling, software_frame_s, voxel_truth_applies)

__all__ = ["REGISTRY", "SUBJECT", "BASELINE", "ShadowMethod", "method_names", "method_module",
           "method_class", "method_section", "method_label", "applies", "default_point", "scaling",
           "preset_keys", "path_settings", "software_frame_s", "voxel_truth_applies"]
