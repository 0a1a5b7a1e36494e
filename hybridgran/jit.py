"""The Numba flags of every kernel in the package, in one place, and a guard for Numba's on-disk cache.

``JIT`` for serial kernels, ``PARALLEL`` (the same plus ``parallel=True``) for the per-particle
``prange`` loops: gather form, each particle sums over its own neighbours and writes only its own
row, so no atomics are needed. ``STRICT`` (no fast-math) for the law's kernels
(:mod:`hybridgran.constitutive.kernels`). ``cache=True`` keeps compiled kernels on disk between runs. Run with
``NUMBA_DISABLE_JIT=1`` for tracebacks; ``$HYBRIDGRAN_THREADS`` sets the thread count. The threading
layer is GNU OpenMP where Numba finds it (below).

Numba invalidates a cached kernel only when *its own* source file changes, not when a function it
calls in another module does (the law's Numba form, the constitutive update): a kernel would keep
running the old callee. :func:`drop_stale_cache` therefore fingerprints every source the kernels
are built from and empties this package's cache when the fingerprint changes; it runs on import,
before any kernel is loaded.
"""

import hashlib
import os
from pathlib import Path

import numba.core.config

# GNU OpenMP before TBB: its threads spin between the ~10 short parallel kernels of a step, where TBB's
# sleep and must be woken for each (the paper bed's timings are in docs/history.md).
# NUMBA_THREADING_LAYER(_PRIORITY) still decide when set.
if "NUMBA_THREADING_LAYER" not in os.environ:
    os.environ.setdefault("NUMBA_THREADING_LAYER_PRIORITY", "omp tbb workqueue")
    numba.core.config.reload_config()


def others_running(stat_path="/proc/stat"):
    """Runnable processes on the machine besides this one (the kernel's procs_running, which counts
    this process too); 0 where /proc/stat cannot be read."""
    try:
        for line in Path(stat_path).read_text().splitlines():
            if line.startswith("procs_running "):
                return max(0, int(line.split()[1]) - 1)
    except (OSError, ValueError):
        pass
    return 0


def wait_policy(busy):
    """OpenMP's wait policy for a machine with ``busy`` other runnable processes: GNU OpenMP's threads
    spin between the step's short parallel kernels, which is fastest alone but, beside one CPU-bound
    process, took the paper bed from 30.0 to 79.6 s; PASSIVE (threads sleep) gave 44.7 s there and
    33.2 s alone (docs/measurements.md): passive where others run, spinning otherwise."""
    return "PASSIVE" if busy > 0 else None


# the policy hybridgran chose, set beside OMP_WAIT_POLICY: child processes inherit both (a bench's cases,
# a sweep's), and a child that finds the two equal chooses again for the machine as it finds it
CHOSEN_POLICY = "HYBRIDGRAN_OMP_WAIT_POLICY"


def choose_wait_policy(environ, busy):
    """Set OMP_WAIT_POLICY in ``environ`` for ``busy`` other runnable processes (:func:`wait_policy`;
    unset: spinning) and return it; a value the user set is kept. One that a parent hybridgran chose
    (marked by :data:`CHOSEN_POLICY`) is not the user's: it described the parent's moment."""
    policy = environ.get("OMP_WAIT_POLICY")
    if policy is not None and policy != environ.get(CHOSEN_POLICY):
        return policy
    chosen = wait_policy(busy)
    for name in ("OMP_WAIT_POLICY", CHOSEN_POLICY):
        if chosen:
            environ[name] = chosen
        else:
            environ.pop(name, None)
    return chosen


# chosen once, before the OpenMP runtime starts (its first parallel region)
choose_wait_policy(os.environ, others_running())

# LLVM's fast-math flags that let it fuse multiply-adds, use reciprocals and reorder the pair sums
# (vectorised); not 'nnan'/'ninf': the blow-up checks must still see NaN and inf.
FASTMATH = {"contract", "arcp", "nsz", "reassoc"}
JIT = dict(cache=True, fastmath=FASTMATH, nogil=True)
PARALLEL = dict(JIT, parallel=True)
# loops whose result must not depend on how a process got its kernels (compiled or from the cache):
# with fast-math the Shepard filter's sums reassociated differently in the two (an ulp, then chaos)
PARALLEL_STRICT = dict(PARALLEL, fastmath=False)
STRICT = dict(cache=True, fastmath=False)

_PACKAGE = Path(__file__).resolve().parent
_KERNEL_DIRS = (_PACKAGE / "sph" / "kernels", _PACKAGE / "constitutive")
_SOURCES = sorted(path for folder in _KERNEL_DIRS for path in folder.glob("*.py"))
_STAMP = "kernel_sources.sha256"


def sources_digest(paths):
    """sha256 over the names and bytes of the source files ``paths`` (those that exist), in order."""
    digest = hashlib.sha256()
    for path in paths:
        if path.is_file():
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def drop_stale_cache(cache_dirs=tuple(folder / "__pycache__" for folder in _KERNEL_DIRS)):
    """Delete the package's Numba cache files when any kernel source changed since they were made.

    The fingerprint is stamped in the first of ``cache_dirs``; every one of them is emptied.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False  # a relocated cache is the user's to manage
    fingerprint = sources_digest(_SOURCES)
    stamp = cache_dirs[0] / _STAMP
    try:
        if stamp.read_text().strip() == fingerprint:
            return False
    except OSError:
        pass
    try:
        for cache_dir in cache_dirs:
            cache_dir.mkdir(exist_ok=True)
            for pattern in ("*.nbi", "*.nbc"):
                for old in cache_dir.glob(pattern):
                    old.unlink(missing_ok=True)
        tmp = stamp.with_name(f".{_STAMP}.{os.getpid()}")
        tmp.write_text(fingerprint + "\n")
        os.replace(tmp, stamp)
    except OSError:
        return False  # read-only install: Numba then recompiles in memory as needed
    return True


drop_stale_cache()
