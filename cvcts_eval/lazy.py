"""Names a package re-exports, loaded on first use (PEP 562).

``cvcts_eval.sweep`` and ``cvcts_eval.report`` offer their main names at the package level
(``from cvcts_eval.sweep import run_sweep``), but importing the package must not load them: the
command line imports each package's ``command`` module to build its parser, and loading the
engines there (GL, Embree, scipy: about 0.9 s) would make ``cvcts-eval --help`` and every refused
argument that slow. So the package's ``__getattr__`` imports a name's module when the name is
first asked for; the modules themselves import at their top as usual.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for ``package`` re-exporting ``name -> submodule``."""
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name: str):
        module = exports.get(name)
        if module is not None:
            value = getattr(importlib.import_module(f"{package}.{module}"), name)
        elif importlib.util.find_spec(f"{package}.{name}") is not None:   # a submodule
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        namespace[name] = value   # asked once
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
