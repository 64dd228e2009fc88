"""Build step of the package (the rest of its configuration is in pyproject.toml): the wheel
carries the static-optimisation kernels compiled for the machine that builds it
(src/musclesolve/staticopt/_precompiled.py), so the first solve after ``pip install`` loads
them instead of compiling them (about 20 s on 2 cores; minutes on a loaded machine).

Set ``MUSCLESOLVE_PRECOMPILE=0`` to build without (the kernels then compile on first use).
Where Numba is missing or the compile fails the build goes on without them, and says so.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

# Loads the two modules of the build's copy on their own (the package's __init__ imports its
# run-time dependencies, which a build environment does not have).
_PRECOMPILE = """
import importlib.util, sys, types
root = sys.argv[1]
for name in ("musclesolve", "musclesolve.staticopt"):
    pkg = types.ModuleType(name)
    pkg.__path__ = [root + "/" + name.replace(".", "/")]
    sys.modules[name] = pkg
for name in ("_kernels", "_precompiled"):
    full = "musclesolve.staticopt." + name
    spec = importlib.util.spec_from_file_location(full, f"{root}/musclesolve/staticopt/{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[full] = mod
    spec.loader.exec_module(mod)
pre = sys.modules["musclesolve.staticopt._precompiled"]
files = pre.precompile(sys.argv[2])
print(f"musclesolve: compiled the solver kernels into the package ({len(files)} files)")
# the wrapping kernels (model/wrapping: cylinder lanes, axial iteration, ellipsoid tangent
# points), in the same folder
for name in ("musclesolve.model", "musclesolve.model.wrapping"):
    pkg = types.ModuleType(name)
    pkg.__path__ = [root + "/" + name.replace(".", "/")]
    sys.modules[name] = pkg
n = 0
for name in ("_cylinder_lanes_kernel", "_cylinder_kernel", "_ellipsoid_kernel", "_frames_kernel"):
    full = "musclesolve.model.wrapping." + name
    path = f"{root}/musclesolve/model/wrapping/{name}.py"
    spec = importlib.util.spec_from_file_location(full, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[full] = mod
    spec.loader.exec_module(mod)
    n += len(pre.precompile(sys.argv[2], mod.KERNELS, module=full, signatures=mod.signature))
print(f"musclesolve: compiled the wrapping kernels into the package ({n} files)")
"""


class BuildPyWithKernels(build_py):
    """build_py, then the compiled kernels into the build's staticopt/_kernel_cache/."""

    def run(self) -> None:
        super().run()
        root = Path(self.build_lib)
        dest = root / "musclesolve" / "staticopt" / "_kernel_cache"
        shutil.rmtree(dest, ignore_errors=True)  # the build folder is kept between builds
        if getattr(self, "editable_mode", False) or os.environ.get("MUSCLESOLVE_PRECOMPILE") == "0":
            return
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        r = subprocess.run(
            [sys.executable, "-c", _PRECOMPILE, str(root), str(dest)], env=env, check=False
        )
        if r.returncode != 0:
            print(
                "musclesolve: the solver kernels were not compiled into the package "
                "(they compile on first use)",
                file=sys.stderr,
            )


setup(cmdclass={"build_py": BuildPyWithKernels})
