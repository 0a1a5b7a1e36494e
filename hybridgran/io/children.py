"""Child processes (a DEM engine, a bench case) that never outlive hybridgran.

:func:`start` runs a command in its own process group (so the group, an MPI launcher's ranks
included, can be ended as one) and, on Linux, asks the kernel to kill the child if hybridgran itself
dies, even by SIGKILL (``PR_SET_PDEATHSIG``). :func:`stop` ends the group: SIGTERM, then SIGKILL
after a grace time. :func:`owned` stops the group whenever the block it guards is left by an
exception: an error, Ctrl-C or the SIGTERM that :func:`stop_signals` turns into an exception.
"""

import ctypes
import os
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager

GRACE_S = 2.0  # between SIGTERM and SIGKILL: time for an engine to close its files
_PR_SET_PDEATHSIG = 1  # linux/prctl.h
# resolved here, in the parent: the child between fork and exec then only calls it (no dlopen there)
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None


def _die_with_parent():  # runs in the child between fork and exec
    _PRCTL(_PR_SET_PDEATHSIG, int(signal.SIGKILL))


def start(cmd, **popen_kwargs):
    """``subprocess.Popen(cmd)`` in a new process group, killed with its parent on Linux."""
    preexec = _die_with_parent if _PRCTL is not None else None
    return subprocess.Popen(cmd, start_new_session=True, preexec_fn=preexec, **popen_kwargs)


def stop(proc, grace_s=GRACE_S):
    """End ``proc``'s process group (SIGTERM, then SIGKILL after ``grace_s``) and reap ``proc``."""
    for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            if proc.poll() is None:
                proc.send_signal(sig)
        try:
            proc.wait(timeout=wait_s)
            break
        except subprocess.TimeoutExpired:
            continue
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # what is left of the group once its leader has exited
    except (ProcessLookupError, PermissionError):
        pass


@contextmanager
def owned(proc):
    """Stop ``proc``'s group if the block raises (anything, KeyboardInterrupt included), then re-raise."""
    try:
        yield proc
    except BaseException:
        stop(proc)
        raise


class Stopped(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP received: raised like Ctrl-C's KeyboardInterrupt so that every cleanup runs."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


RETRY_S = 0.02  # a signal that lands while Numba compiles is delivered again after this


_HELD = [0]  # depth of hold_stops blocks in this process


@contextmanager
def hold_stops():
    """A stop that lands in this block is raised after it: for steps that must not be cut in two (a
    temporary file made but not yet named, so that no cleanup could find it)."""
    _HELD[0] += 1
    try:
        yield
    finally:
        _HELD[0] -= 1


def numba_compiling():
    """Whether this thread holds Numba's compiler lock. An exception raised in there is swallowed by
    an llvmlite ctypes callback (the signal is lost) or leaves a kernel's cache entry half made (a
    RuntimeError from Numba's cache), so a stop waits for the compile to end."""
    lock = sys.modules.get("numba.core.compiler_lock")
    return lock is not None and lock.global_compiler_lock.is_locked()


@contextmanager
def stop_signals(signums=(signal.SIGINT, signal.SIGTERM, signal.SIGHUP)):
    """While the block runs, ``signums`` raise :class:`Stopped` (in the main thread; elsewhere a no-op),
    once no Numba compile and no :func:`hold_stops` block is under way. SIGINT is taken only where
    Python's own Ctrl-C handler has it (not where a shell started hybridgran with SIGINT ignored). A
    forked child (a figure worker, which its pool ends by SIGTERM) dies of the signal as by default."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    owner = os.getpid()

    def raise_stopped(signum, frame):
        if os.getpid() != owner:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        if _HELD[0] or numba_compiling():
            timer = threading.Timer(RETRY_S, os.kill, (owner, signum))
            timer.daemon = True
            timer.start()
            return
        raise Stopped(signum)

    signums = [s for s in signums if s != signal.SIGINT or signal.getsignal(s) is signal.default_int_handler]
    previous = {s: signal.signal(s, raise_stopped) for s in signums}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
