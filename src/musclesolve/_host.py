"""Facts about the machine this process runs on."""

from __future__ import annotations

import os
import platform

#: flags for the C kernels compiled on this host (with ``-shared -fPIC -ffp-contract=off``,
#: which keep their results those of the Numba kernels and of CasADi): -O3; no errno from
#: libm, so that sqrt is one instruction (measured: cylinder lanes 0.75 → 0.55 µs each, as
#: fast as Numba's); the host's instruction set on x86-64, as Numba compiles for it (the
#: cylinder's axial iteration's derivative loops: 4.7 → 3.7 ms for 300 lanes with 13
#: directions; the tape interpreter's lane loops vectorised; a library's key then names the
#: CPU)
KERNEL_CFLAGS = ("-O3", "-fno-math-errno") + (
    ("-march=native",) if platform.machine().lower() in ("x86_64", "amd64") else ()
)


def usable_cpus() -> int:
    """The CPUs this process may run on: ``os.sched_getaffinity`` (a container's or
    ``taskset``'s limit), else ``os.cpu_count``; at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except (AttributeError, OSError):  # not on Linux
        return max(os.cpu_count() or 1, 1)


#: environment variables that make numpy or its BLAS pick other kernels (and so, possibly,
#: other summation orders) under the same numpy: OpenBLAS's core type and architecture,
#: MKL's instruction set and reproducibility mode, numpy's CPU-feature dispatch
NUMERIC_KERNEL_VARIABLES = (
    "OPENBLAS_CORETYPE",
    "OPENBLAS_ARCH",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_CBWR",
    "NPY_DISABLE_CPU_FEATURES",
    "NPY_ENABLE_CPU_FEATURES",
)


def numeric_kernel_environment() -> tuple[str, ...]:
    """``NAME=value`` for each of :data:`NUMERIC_KERNEL_VARIABLES` that is set, in that order:
    part of the key of a check whose answer depends on numpy's and its BLAS's kernels."""
    return tuple(f"{n}={os.environ[n]}" for n in NUMERIC_KERNEL_VARIABLES if n in os.environ)
