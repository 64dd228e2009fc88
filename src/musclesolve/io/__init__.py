"""File input and output: the only part of musclesolve that touches files.

The names below load lazily (PEP 562): reading a setup file (:mod:`musclesolve.io.
opensim_setup`) imports this package, and the command line starts its figure process right
after that, before numpy is imported (:mod:`musclesolve.report.figure_process`).
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the names below, for type checkers; at run time they load lazily
    from musclesolve.io.atomic import atomic_write
    from musclesolve.io.storage import Storage, read_storage, write_storage

__all__ = ["Storage", "atomic_write", "read_storage", "write_storage"]

_LAZY = {
    "Storage": "musclesolve.io.storage",
    "atomic_write": "musclesolve.io.atomic",
    "read_storage": "musclesolve.io.storage",
    "write_storage": "musclesolve.io.storage",
}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'musclesolve.io' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
