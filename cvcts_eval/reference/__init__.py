"""The ground truth every method is scored against, traced on the CPU with Embree. No GL here.

One module a question, lowest first (each imports only those above it):

* :mod:`.arrays` -- the checks every array passes before Embree sees it (float64 in, shapes,
  finite values, float32 C-contiguous out).
* :mod:`.cache` -- the on-disk cache of results (format version 3: a JSON header with dtype,
  shape and sha256, then the bytes), its folder check and its keys.
* :mod:`.embree` -- :class:`~.embree.EmbreeScene`, the one validating wrapper around embreex:
  a scene's triangles recentred on the render origin, occlusion and closest-hit queries.
* :mod:`.shadow_rays` -- hard and soft shadow rays from G-buffer points (the mesh truth), with
  the shadow-ray offset, and their cached twins.
* :mod:`.primary_rays` -- the independent primary-ray check of the G-buffer, and its cached twin.
* :mod:`.voxel_truth` -- hard shadows traced exactly through a voxel method's own voxels (the
  voxels' error apart from the tracer's).

Import what you need from the module that answers it (``from cvcts_eval.reference.shadow_rays
import hard_shadows_cached``); this package re-exports nothing, so a name has one home.
"""
