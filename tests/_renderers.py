"""Frames of the shared G-buffer and one method, with that method's views at hand (what the GL
tests use): a thin layer over :class:`cvcts_eval.gl.frame.FrameRenderer`."""

from __future__ import annotations

import numpy as np

from cvcts_eval.gl.frame import FrameRenderer


class SingleMethodRenderer(FrameRenderer):
    """Frames of the shared G-buffer and one method (``METHOD``), that method's figures from
    :meth:`frame`, its buffers from :meth:`read_outputs` and the method itself as ``method``."""

    METHOD: str = ""

    def __init__(self, scene, ctx=None, *, origin=None, **options):
        super().__init__(scene, (self.METHOD,), ctx, origin=origin,
                         options={self.METHOD: options})
        self.method = self.methods[self.METHOD]
        self.cascades = None

    def frame(self, camera_position=None) -> dict:
        record = super().frame(camera_position)
        self.cascades = self.method.cascades
        return self.method_figures(record, self.METHOD)

    def read_outputs(self) -> dict[str, np.ndarray]:
        return self.read(self.METHOD)

    def memory(self) -> dict:
        return self.method.memory()


class CvctsRenderer(SingleMethodRenderer):
    """The shared G-buffer and CVCTS alone, with its cascades and voxels at hand."""

    METHOD = "cvcts"

    def cascades_for(self, camera_position=None):
        return self.method.cascades_for(camera_position)

    def voxels(self, index: int) -> np.ndarray:
        return self.method.voxels(index)


class CsmRenderer(SingleMethodRenderer):
    """The shared G-buffer and CSM alone."""

    METHOD = "csm"

    def fit(self):
        return self.method.fit()
