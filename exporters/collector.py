"""Python's cycle collector held off while a model is read, checked or written."""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """Reading, checking and writing make millions of small objects without reference
    cycles; the cycle collector would walk all of them again and again as they
    accumulate. Usable as a decorator."""
    was_on = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_on:
            gc.enable()
