"""Terminal conventions shared by the commands."""

import os
import sys


def progress_wanted():
    """Progress bars only on a terminal, and never when HYBRIDGRAN_QUIET is set (CI, batch runs)."""
    return not os.environ.get("HYBRIDGRAN_QUIET") and sys.stderr.isatty()
