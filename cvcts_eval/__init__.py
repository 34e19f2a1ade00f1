"""cvcts_eval: a testbed for Cascaded Voxel Cone-Traced Shadows.

The pieces, by room (see the README):

- :mod:`cvcts_eval.config`, :mod:`cvcts_eval.scene`: scene files to validated, placed geometry;
- :mod:`cvcts_eval.methods`: the shadow methods' registry; each method's settings, math and
  passes in its own package (``methods/cvcts``, ``methods/csm``);
- :mod:`cvcts_eval.gl`: what every method's GL work shares (context, programs, G-buffer, frame);
- :mod:`cvcts_eval.reference`: Embree, the ground truth; :mod:`cvcts_eval.sweep`,
  :mod:`cvcts_eval.report`, :mod:`cvcts_eval.stress`: grids of points, the report, the stress
  suite;
- :mod:`cvcts_eval.cli`: the ``cvcts-eval`` command.
"""

from .errors import (ArrayValidationError, ConfigError, CvctsError, GLResourceError,
                     GLUnavailableError, MeshError)

__version__ = "0.1.0"

__all__ = ["CvctsError", "ConfigError", "MeshError", "GLUnavailableError", "GLResourceError",
           "ArrayValidationError", "__version__"]
