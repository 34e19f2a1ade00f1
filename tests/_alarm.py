"""A deadline for one call in a test: a hang fails the case in seconds instead of stopping CI."""

from __future__ import annotations

import contextlib
import signal


class Hang(Exception):
    """Raised in the main thread when the deadline passes."""


@contextlib.contextmanager
def alarm(seconds: int):
    def fire(signum, frame):
        raise Hang(f"no answer in {seconds} s")

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
