"""Memory budgets of the service's processes: an address-space cap (RLIMIT_AS) under which
an allocation beyond the budget raises MemoryError in Python (the request or job fails
"out of memory") instead of the kernel's OOM killer taking the process, or the machine,
down. Used by the worker pool processes (``workers.tasks``), the API process
(``armature serve``) and the API's own child processes (the live rig builders)."""

from __future__ import annotations

import contextlib
import importlib
import logging

log = logging.getLogger("armature.memory")

#: Native libraries the core loads lazily, loaded *before* a cap: under the cap a late
#: dlopen fails and trimesh, for one, then reports a missing module ("No module named
#: 'rtree'") instead of running out of memory.
NATIVE_MODULES = ("numpy", "scipy.sparse.linalg", "scipy.spatial", "scipy.ndimage", "trimesh",
                  "rtree", "qdldl", "fast_simplification", "pygltflib")


def address_space_bytes() -> int:
    """This process's current virtual size (VmSize), 0 when /proc cannot tell."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def load_native_modules() -> None:
    for name in NATIVE_MODULES:
        with contextlib.suppress(ImportError):
            importlib.import_module(name)


def apply_memory_limit(megabytes: int, *, headroom_mb: int = 512) -> int:
    """Cap this process's address space at ``megabytes`` MiB (0: no cap); returns the cap
    set in bytes (0 for none). Never raises the hard limit, and never sets a cap below
    the current size + ``headroom_mb`` (a cap at or below what the process already maps
    breaks everything it does next: SQLite could not map its WAL index)."""
    if megabytes <= 0:
        return 0
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    want = megabytes * 1024 * 1024
    floor = address_space_bytes() + headroom_mb * 1024 * 1024
    if want < floor:
        log.warning("memory limit of %s MiB is below this process's size + %s MiB; "
                    "using %d MiB", megabytes, headroom_mb, floor >> 20)
        want = floor
    if hard != resource.RLIM_INFINITY:
        want = min(want, hard)
    resource.setrlimit(resource.RLIMIT_AS, (want, hard))
    return want
