"""Every name the benchmark scripts import from musclesolve (and from each other) exists.

The benchmarks are run by hand, not by the suite, and import their names inside ``main()``:
a renamed or removed function went unnoticed there (``benchmarks/joint_reaction.py`` imported
``contact.joint_reaction._external_body_loads`` for sessions after it was removed). This reads
each script's imports from its syntax tree, without running it, and resolves every name.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(BENCHMARKS.glob("*.py"))
LOCAL = {p.stem for p in SCRIPTS}


def _imports(path: Path) -> list[tuple[str, str | None, int]]:
    """(module, name or None for ``import module``, line) of the script's musclesolve and
    benchmark-local imports, wherever they are in the file."""
    out: list[tuple[str, str | None, int]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            root = node.module.split(".")[0]
            if root == "musclesolve" or root in LOCAL:
                out += [(node.module, a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [
                (a.name, None, node.lineno)
                for a in node.names
                if a.name.split(".")[0] == "musclesolve"
            ]
    return out


def _module(name: str):
    if name.split(".")[0] in LOCAL:
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    return importlib.import_module(name)


def test_the_check_sees_the_imports_of_every_script():
    # not vacuous: the scripts are found and most import from musclesolve (17 of 21 here;
    # the others run musclesolve in child processes from code in strings, not checked)
    assert len(SCRIPTS) >= 15
    assert sum(bool(_imports(p)) for p in SCRIPTS) >= 15


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_every_imported_name_exists(script: Path, monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    missing = []
    for module, name, line in _imports(script):
        try:
            mod = _module(module)
        except ImportError as exc:
            if module.split(".")[0] == "musclesolve":
                missing.append(f"line {line}: import {module}: {exc}")
            continue  # an optional dependency of a local helper, not ours
        if name is not None and name != "*" and not hasattr(mod, name):
            try:
                importlib.import_module(f"{module}.{name}")  # a submodule
            except ImportError:
                missing.append(f"line {line}: {module} has no {name!r}")
    assert not missing, f"{script.name}: " + "; ".join(missing)
