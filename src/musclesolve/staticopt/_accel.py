"""Whether the compiled kernels (:mod:`musclesolve.staticopt._kernels`, Numba) can be used, and
the one way to get one. Without Numba every caller falls back to its numpy code."""

from __future__ import annotations

import functools
import importlib
import importlib.util
from collections.abc import Callable
from typing import Any

__all__ = ["compiled_available", "kernel"]


@functools.cache
def _numba_installed() -> bool:
    return importlib.util.find_spec("numba") is not None


def compiled_available() -> bool:
    """True when Numba is installed (the kernels compile on first use and are cached)."""
    return _numba_installed()


def kernel(name: str) -> Callable[..., Any] | None:
    """The compiled kernel ``name`` of :mod:`musclesolve.staticopt._kernels`, or None without
    Numba."""
    if not compiled_available():
        return None
    module = importlib.import_module("musclesolve.staticopt._kernels")
    fn: Callable[..., Any] = getattr(module, name)
    return fn
