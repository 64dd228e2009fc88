"""Figures as files: a matplotlib figure's PNG bytes, and PNG files written into a folder.

The report modules build the figures; this module turns them into bytes and files, so that no
module outside :mod:`musclesolve.io` writes one.
"""

from __future__ import annotations

import io
import os
import struct
import threading
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["PngEncoder", "png_bytes", "rgba_png_bytes", "write_pngs", "write_pngs_staged"]


def png_bytes(fig: Any, *, dpi: float, **savefig_kwargs: Any) -> bytes:
    """The PNG file of the matplotlib figure ``fig`` at ``dpi`` [dots per inch], as bytes
    (``fig.savefig`` into memory; further keywords go to it, e.g. ``pil_kwargs``)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, **savefig_kwargs)
    return buf.getvalue()


def rgba_png_bytes(rgba: Any, *, dpi: float, compress_level: int = 1) -> bytes:
    """The PNG file of the image ``rgba`` (rows top to bottom, RGBA, uint8) at ``dpi`` [dots
    per inch], as bytes: 8-bit RGBA, every row unfiltered (PNG filter type 0), deflated by
    zlib at ``compress_level``, with the chunks matplotlib's ``savefig`` writes through PIL
    (the "Software" text, the resolution in pixels per metre) — the same pixels and metadata
    as ``savefig`` of the same figure (``tests/test_report.py`` decodes both), encoded here
    with numpy and zlib instead of PIL.

    Why: PIL chooses a filter for every row by trying all five, which on the figures of a
    gait trial (white for the most part) makes files no smaller and takes about twice as
    long as deflating the raw rows (gait2392's four figures: 0.19 s against 0.08 s of CPU,
    ``benchmarks/figures.py``); and PIL need not be imported.
    """
    import matplotlib
    import numpy as np

    rgba = np.asarray(rgba)
    if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4:
        raise ValueError(
            f"an RGBA image (rows, columns, 4) of uint8, not {rgba.dtype} {rgba.shape}"
        )
    h, w = rgba.shape[:2]
    rows = np.zeros((h, 1 + 4 * w), dtype=np.uint8)  # each row: filter type 0, then its pixels
    rows[:, 1:] = rgba.reshape(h, 4 * w)
    software = f"Matplotlib version{matplotlib.__version__}, https://matplotlib.org/"
    ppm = int(dpi / 0.0254 + 0.5)  # pixels per metre, rounded as PIL rounds them
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)),
            _chunk(b"tEXt", b"Software\0" + software.encode("latin-1")),
            _chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)),
            _chunk(b"IDAT", zlib.compress(rows.data, compress_level)),
            _chunk(b"IEND", b""),
        ]
    )


class PngEncoder:
    """Images encoded as PNG files (:func:`rgba_png_bytes`) in the background, each in a
    thread of its own, while the caller draws the next one.

    zlib's deflate, two fifths of a trial's drawing time (gait2392's four figures: 69 ms of
    0.36 s, cProfile), releases the GIL, so on a machine with a free core the encoding of
    one figure costs no time beside the drawing of the next. The bytes are those of
    :func:`rgba_png_bytes` called in the caller's thread.
    """

    def __init__(self, *, dpi: float, compress_level: int = 1) -> None:
        self._dpi = dpi
        self._level = compress_level
        self._jobs: dict[str, tuple[threading.Thread, list[tuple[bool, Any]]]] = {}

    def add(self, name: str, rgba: Any) -> None:
        """Start encoding the image ``rgba`` (rows top to bottom, RGBA, uint8; not changed
        afterwards) as the PNG file ``name``."""
        if name in self._jobs:
            raise ValueError(f"an image named {name!r} is already being encoded")
        box: list[tuple[bool, Any]] = []

        def encode() -> None:
            try:
                box.append((True, rgba_png_bytes(rgba, dpi=self._dpi, compress_level=self._level)))
            except BaseException as exc:  # raised again in the caller's thread, by get()
                box.append((False, exc))

        thread = threading.Thread(target=encode, name=f"png {name}", daemon=True)
        thread.start()
        self._jobs[name] = (thread, box)

    @property
    def names(self) -> list[str]:
        """The images added, in order."""
        return list(self._jobs)

    def get(self, name: str) -> bytes:
        """The PNG bytes of ``name`` (waits for them); the encoding's error, if it raised."""
        thread, box = self._jobs[name]
        thread.join()
        ok, value = box[0]
        if not ok:
            raise value
        return value


def _chunk(kind: bytes, data: bytes) -> bytes:
    """A PNG chunk: length, type, data, CRC-32 of type and data."""
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def write_pngs(folder: str | os.PathLike[str], files: Mapping[str, bytes]) -> list[Path]:
    """Write each ``file name → PNG bytes`` of ``files`` into the existing ``folder`` as it is
    (for a staging folder, :class:`musclesolve.io.results.StagedOutput`, that is moved into
    place as a whole); return the paths in the order of ``files``."""
    root = Path(folder)
    paths = []
    for name, data in files.items():
        p = root / name
        p.write_bytes(data)
        paths.append(p)
    return paths


def write_pngs_staged(folder: str | os.PathLike[str], files: Mapping[str, bytes]) -> list[Path]:
    """Write ``files`` (``file name → PNG bytes``) into ``folder`` (created if needed) all
    together: through a staging folder (:func:`musclesolve.io.results.staged_output`), so that
    either every file appears or none does; return the paths in the order of ``files``.

    Raises
    ------
    InputError
        ``folder`` is an existing file, or cannot be created, or a file name would leave it.
    """
    from musclesolve.io.results import staged_output

    with staged_output(folder) as stage:
        for name, data in files.items():
            stage.path(name).write_bytes(data)
        stage.commit()
    return [Path(folder) / name for name in files]
