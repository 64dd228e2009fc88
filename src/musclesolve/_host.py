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
