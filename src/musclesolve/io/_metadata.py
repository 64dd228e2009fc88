"""The installed version of a distribution, without :mod:`importlib.metadata` where it can.

``importlib.metadata`` costs 10–11 ms to import (it pulls in :mod:`email`, :mod:`zipfile`,
:mod:`csv` …) on the benchmarks' 2-core machine, for one string per run: the pandas version
written into a Parquet file's schema metadata (:mod:`musclesolve.io.table_files`) and the
package's own version in the report. :func:`distribution_version` finds the same answer the
way ``importlib.metadata.version`` does for an ordinary installation — the first entry of
:data:`sys.path` holding a ``<name>-<version>.dist-info`` folder, the ``Version`` field of its
``METADATA`` — and asks ``importlib.metadata`` itself for anything else (``.egg-info``, a
zip file on the path, several candidates in one folder).
"""

from __future__ import annotations

import os
import re
import sys

__all__ = ["distribution_version"]


def _normalized(name: str) -> str:
    """A project name as the packaging specifications compare them (PEP 503)."""
    return re.sub(r"[-_.]+", "_", name).lower()


def _fast_version(name: str) -> str | None:
    """The version from the first ``.dist-info`` on the path; None when the fast way cannot
    tell (the caller then asks :mod:`importlib.metadata`)."""
    want = _normalized(name)
    for entry in sys.path:
        folder = entry or "."
        try:
            names = os.listdir(folder)
        except OSError:  # not a folder (a zip file, a missing entry …)
            if os.path.isfile(folder):
                return None  # importlib.metadata looks inside zip files too
            continue
        found = [
            n
            for n in names
            if n.endswith((".dist-info", ".egg-info"))
            and _normalized(n.rsplit(".", 1)[0].split("-", 1)[0]) == want
        ]
        if not found:
            continue
        if len(found) != 1 or not found[0].endswith(".dist-info"):
            return None
        try:
            with open(os.path.join(folder, found[0], "METADATA"), encoding="utf-8") as fh:
                for line in fh:
                    if line in ("\n", "\r\n"):  # the end of the headers
                        break
                    if line.startswith("Version:"):
                        return line[len("Version:") :].strip()
        except OSError:
            return None
        return None
    return None


def distribution_version(name: str) -> str | None:
    """The installed version of the distribution ``name`` (what
    ``importlib.metadata.version(name)`` returns), or None when it is not installed."""
    v = _fast_version(name)
    if v is not None:
        return v
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None
