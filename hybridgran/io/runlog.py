"""``run.log`` in a command's output folder: what made the run (the command line, the effective
configuration, the versions of hybridgran, its engines and main libraries), the wall time of each
stage and every warning, through Python :mod:`logging` (logger ``hybridgran``; modules log to
``logging.getLogger(__name__)``).

Warnings go through :func:`logging.captureWarnings`, so each one lands in the log and still prints
on stderr as one line, as before.
"""

import contextlib
import importlib.metadata
import logging
import platform
import sys
import time
from pathlib import Path

LOG_NAME = "run.log"
LIBRARIES = ("numpy", "numba", "scipy", "meshio", "matplotlib")
LOG_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"
log = logging.getLogger("hybridgran")


def versions(engines=()):
    """{name: version or None} of Python, hybridgran, :data:`LIBRARIES` and the DEM ``engines`` named."""
    from hybridgran import __version__
    from hybridgran import engines as engine_registry

    out = {"python": platform.python_version(), "hybridgran": __version__}
    for name in LIBRARIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    for name in engines:
        out[name] = engine_registry.get(name).version()
    return out


def _stderr_warning(record):
    """Warnings keep their one stderr line (the format :func:`hybridgran.cli.one_line_warning` gives)."""
    return record.name == "py.warnings"


def _one_line(record):
    """A captured warning without the newline :func:`warnings.formatwarning` ends it with."""
    record.msg, record.args = str(record.getMessage()).rstrip("\n"), ()
    return True


@contextlib.contextmanager
def run_log(out_dir, command, config, engines=()):
    """Log to ``out_dir/run.log`` for the block: a header with ``command`` (the command line),
    ``config`` (a dict of the effective inputs) and :func:`versions`, then whatever is logged and
    warned inside, then the total wall time or the error that ended the block. Yields the log path."""
    path = Path(out_dir) / LOG_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    file_handler = logging.FileHandler(path, mode="a", encoding="utf-8")
    file_handler.setFormatter(logging.Formatter(LOG_FORMAT))
    stderr_handler = logging.StreamHandler(sys.stderr)
    stderr_handler.setFormatter(logging.Formatter("%(message)s"))
    stderr_handler.addFilter(_stderr_warning)
    py_warnings = logging.getLogger("py.warnings")
    saved_level = log.level
    log.setLevel(logging.INFO)
    log.addHandler(file_handler)
    py_warnings.addFilter(_one_line)
    py_warnings.addHandler(file_handler)
    py_warnings.addHandler(stderr_handler)
    py_warnings.propagate = False
    logging.captureWarnings(True)
    start = time.perf_counter()
    try:
        log.info("command: %s", command)
        log_values(config, "option")
        for name, version in versions(engines).items():
            log.info("version %s %s", name, version or "not installed")
        yield path
    except BaseException as exc:
        log.error("ended by %s: %s (after %.1f s)", type(exc).__name__, exc, time.perf_counter() - start)
        raise
    else:
        log.info("finished in %.1f s", time.perf_counter() - start)
    finally:
        logging.captureWarnings(False)
        for logger in (log, py_warnings):
            logger.removeHandler(file_handler)
        py_warnings.removeHandler(stderr_handler)
        py_warnings.removeFilter(_one_line)
        py_warnings.propagate = True
        log.setLevel(saved_level)
        file_handler.close()


@contextlib.contextmanager
def stage(name):
    """Log the wall time of the block as stage ``name``."""
    start = time.perf_counter()
    log.info("stage %s: started", name)
    yield
    log.info("stage %s: %.1f s", name, time.perf_counter() - start)


def log_values(values, prefix="result"):
    """Log a flat or nested dict (the effective scene, a summary), one ``prefix key = value`` a line."""
    for key, value in values.items():
        if isinstance(value, dict):
            log_values(value, f"{prefix} {key}")
        else:
            log.info("%s %s = %s", prefix, key, value)
