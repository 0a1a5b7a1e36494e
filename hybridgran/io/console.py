"""Terminal conventions shared by the commands."""

import contextlib
import os
import sys

QUIET_VARIABLE = "HYBRIDGRAN_QUIET"  # inherited by the processes a command starts


def quiet_wanted():
    return bool(os.environ.get(QUIET_VARIABLE))


def progress_wanted():
    """Progress bars only on a terminal, and never when HYBRIDGRAN_QUIET is set (--quiet, CI, batch runs)."""
    return not quiet_wanted() and sys.stderr.isatty()


def say(text):
    """A progress line on stdout, unless quiet."""
    if not quiet_wanted():
        print(text, flush=True)


@contextlib.contextmanager
def quiet(on=True):
    """HYBRIDGRAN_QUIET set for the block when ``on`` (``--quiet``), restored after it."""
    saved = os.environ.get(QUIET_VARIABLE)
    if on:
        os.environ[QUIET_VARIABLE] = "1"
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(QUIET_VARIABLE, None)
        else:
            os.environ[QUIET_VARIABLE] = saved
