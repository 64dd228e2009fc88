"""The layout rule of DESIGN.md: ``io/`` is the only place that opens files (issue 17).

Every module of the package outside ``musclesolve/io`` is parsed and each call that reads,
writes, creates or removes a file or folder is reported (file, line, call). The two on-disk
caches of compiled code are the exceptions, listed with their reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

import musclesolve

PKG = Path(musclesolve.__file__).resolve().parent

#: Modules outside io/ allowed to touch files, and why.
EXCEPTIONS = {
    "model/compiled.py": "cache of CasADi functions compiled to C (compiled code, not data)",
    "staticopt/_precompiled.py": "Numba's cache of compiled kernels (compiled code, not data)",
    "model/wrapping/_native.py": "reads SciPy's LAPACK extension module for the name of the "
    "OpenBLAS it links, whose dgetrf/dgetri the ellipsoid's C kernel calls (compiled code, "
    "not data)",
    "report/figure_process.py": "pickles messages over its child process's stdin/stdout pipes "
    "(inter-process messages; it opens no file)",
}

#: ``<anything>.name(...)`` calls that touch files whatever their receiver
_METHODS = {
    "open",
    "read_text",
    "write_text",
    "read_bytes",
    "write_bytes",
    "touch",
    "mkdir",
    "unlink",
    "rmdir",
    "savefig",
    "to_csv",
    "to_parquet",
    "to_json",
    "to_pickle",
    "to_hdf",
    "to_excel",
    "read_csv",
    "read_parquet",
    "read_table",
    "read_pickle",
    "savez",
    "savez_compressed",
    "loadtxt",
    "savetxt",
    "genfromtxt",
    "tofile",
    "fromfile",
}
#: ``module.name(...)`` calls that touch files for these receivers only (``str.replace``,
#: ``list.remove``, ``json.loads`` of a string are not file access)
_MODULE_CALLS = {
    "np": {"load", "save", "memmap"},
    "numpy": {"load", "save", "memmap"},
    "json": {"load", "dump"},
    "pickle": {"load", "dump"},
    "os": {"open", "fdopen", "remove", "unlink", "rename", "replace", "makedirs", "rmdir"},
    "tempfile": {"mkstemp", "mkdtemp", "TemporaryDirectory", "NamedTemporaryFile"},
    "shutil": {"copy", "copy2", "copyfile", "copytree", "move", "rmtree"},
}


def file_calls(path: Path) -> list[str]:
    """``line: call`` of every call in ``path`` that touches a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    hits = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        if isinstance(f, ast.Name) and f.id == "open":
            hits.append(f"{node.lineno}: open()")
        elif isinstance(f, ast.Attribute):
            recv = f.value.id if isinstance(f.value, ast.Name) else None
            if f.attr in _METHODS or (recv in _MODULE_CALLS and f.attr in _MODULE_CALLS[recv]):
                hits.append(f"{node.lineno}: {recv or '…'}.{f.attr}()")
    return sorted(hits, key=lambda h: int(h.split(":")[0]))


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if p.relative_to(PKG).parts[0] != "io")


def test_only_io_opens_files():
    found = {}
    for p in _modules():
        rel = p.relative_to(PKG).as_posix()
        if rel in EXCEPTIONS:
            continue
        hits = file_calls(p)
        if hits:
            found[rel] = hits
    assert found == {}, (
        "modules outside musclesolve/io that touch files (move the reading/writing into io/): "
        + "; ".join(f"{k}: {', '.join(v)}" for k, v in found.items())
    )


def test_the_exceptions_exist_and_are_needed():
    """Each listed exception is a module that does touch files (else drop it from the list),
    which also shows that the scan finds such calls."""
    for rel in EXCEPTIONS:
        assert (PKG / rel).is_file(), rel
        assert file_calls(PKG / rel), f"{rel} touches no file: remove it from EXCEPTIONS"


def test_the_scan_finds_each_kind_of_call(tmp_path):
    src = tmp_path / "m.py"
    src.write_text(
        "import numpy as np, json, os\n"
        "open('x')\n"
        "fig.savefig(p)\n"
        "np.load(p)\n"
        "json.load(fh)\n"
        "os.replace(a, b)\n"
        "'a'.replace('a', 'b')\n"
        "json.loads(s)\n"
        "items.remove(x)\n",
        encoding="utf-8",
    )
    assert file_calls(src) == [
        "2: open()",
        "3: fig.savefig()",
        "4: np.load()",
        "5: json.load()",
        "6: os.replace()",
    ]
