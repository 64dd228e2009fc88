"""File input and output: the only part of musclesolve that touches files."""

from musclesolve.io.atomic import atomic_write
from musclesolve.io.storage import Storage, read_storage, write_storage

__all__ = ["Storage", "atomic_write", "read_storage", "write_storage"]
