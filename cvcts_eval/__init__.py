"""cvcts_eval: a testbed for Cascaded Voxel Cone-Traced Shadows.

The pieces, by room (see the README):

- :mod:`cvcts_eval.config`, :mod:`cvcts_eval.scene`: scene files to validated, placed geometry;
- :mod:`cvcts_eval.cascades`: cascade snapping, selection and memory, float64, no GL;
- :mod:`cvcts_eval.gl`: the only code that imports moderngl (context, passes, pipeline);
- :mod:`cvcts_eval.cli`: the ``cvcts-eval`` command.
"""

from .errors import (ArrayValidationError, ConfigError, CvctsError, GLResourceError,
                     GLUnavailableError, MeshError)

__version__ = "0.1.0"

__all__ = ["CvctsError", "ConfigError", "MeshError", "GLUnavailableError", "GLResourceError",
           "ArrayValidationError", "__version__"]
