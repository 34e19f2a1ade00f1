"""One error family for everything a user can get wrong.

Every error names where the problem is (a file, or ``--set`` for a command-line override), which
key, and why, so the CLI can print ``error: FILE: KEY: reason`` on one line and exit with status 2
(3 for a :class:`ResultError`: the input was accepted, but what came out failed a validity
check, so no figure is reported).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path

__all__ = [
    "one_line",
    "exception_text",
    "did_you_mean",
    "CvctsError",
    "ConfigError",
    "MeshError",
    "GLUnavailableError",
    "GLResourceError",
    "ArrayValidationError",
    "ResultError",
]


class CvctsError(Exception):
    """Base of every error cvcts_eval raises on bad input or a missing capability.

    Parameters
    ----------
    source : str or Path
        The file (or ``"--set"``, ``"<gl>"``, ...) the problem comes from.
    key : str
        The dotted key inside it (``"cvcts.cascade_resolution"``, ``"objects[0].mesh"``), or
        ``"-"`` when the problem concerns the whole source.
    reason : str
        What is wrong, in one line.
    """

    #: The CLI's exit status for this error.
    exit_status = 2

    def __init__(self, source: str | Path, key: str, reason: str):
        self.source = str(source)
        self.key = key
        self.reason = one_line(reason, limit=None)  # one line, always
        super().__init__(f"{self.source}: {self.key}: {self.reason}")


class ConfigError(CvctsError):
    """A scene file or override is malformed, has an unknown key, a wrong type or a bad value."""


class MeshError(ConfigError):
    """A mesh file is missing, unreadable, truncated, empty or holds invalid geometry."""


class GLUnavailableError(CvctsError):
    """No OpenGL 4.5 core context could be created (missing libEGL, driver, or GL version)."""


class GLResourceError(CvctsError):
    """The GL driver refused an allocation or reported an error after a GL call."""


class ArrayValidationError(CvctsError):
    """An array handed to Embree or GL has the wrong shape, dtype, layout or non-finite values."""


class ResultError(CvctsError):
    """A result failed a validity check after the input was accepted: the GPU's G-buffer and
    Embree's primary rays disagree on more pixels than rounding explains, or a method's buffer is
    empty where the G-buffer has geometry. Every figure of such a run would be wrong, so none is
    reported (exit status 3)."""

    exit_status = 3


# One helper each for what every error message needs ------------------------------------------

def one_line(text: object, limit: int | None = 400) -> str:
    """``text`` on one line (runs of whitespace, newlines included, become one space), cut to
    ``limit`` characters with ``...`` (None: never cut)."""
    text = " ".join(str(text).split())
    return text if limit is None or len(text) <= limit else text[:limit - 3] + "..."


def exception_text(exc: BaseException) -> str:
    """``Type: message`` of ``exc`` on one line (``Type`` alone when it has no message)."""
    text = one_line(exc, limit=None)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the known name closest to ``name``, or ``""``."""
    close = difflib.get_close_matches(name, sorted(known), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""
