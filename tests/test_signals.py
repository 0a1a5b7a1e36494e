"""SIGINT and SIGTERM end hybridgran's whole process tree with one line and a resumable state; an
engine never outlives hybridgran, not even a SIGKILL of it (hybridgran.io.children, and the binary
started directly: hybridgran.engines.lammps)."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from test_checkpoint import ROOT, cli, finish, until_new_checkpoint

from hybridgran.io.files import read_json
from hybridgran.sph.run import CHECKPOINT

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONWARNINGS": "ignore"}


def alive(pid):
    """Whether process ``pid`` exists and is not a zombie (from /proc: psutil is not a dependency)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def gone(pids, within_s=5.0):
    end = time.perf_counter() + within_s
    while time.perf_counter() < end:
        if not any(alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stopped_collapse_prints_one_line_and_resumes(tmp_path, sig):
    out = tmp_path / "run"
    proc = cli(out)
    until_new_checkpoint(proc, out)  # the first checkpoint: the collapse has begun
    time.sleep(0.05)
    assert proc.poll() is None
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    lines = err.strip().splitlines()
    assert lines == [f"hybridgran collapse: stopped by {sig.name}; --resume continues from its last checkpoint"]
    assert (out / CHECKPOINT).is_file() and read_json(out / "summary.json")["status"] == "partial"
    for folder in (out, out / "frames"):
        assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no temporaries left
    finish(cli(out, "--resume"))
    assert read_json(out / "summary.json")["status"] == "ok"


def _compiler_lock():
    from numba.core.compiler_lock import global_compiler_lock

    return global_compiler_lock


def _held():
    from hybridgran.io.children import hold_stops

    return hold_stops()


@pytest.mark.parametrize("holder", [_compiler_lock, _held], ids=["numba compile", "hold_stops"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_waits_for_a_compile_or_a_held_step_to_end(sig, holder):
    """A stop that lands in Numba's compiler would be swallowed by a ctypes callback or break the
    kernel's cache entry; one between making a temporary file and naming it would leave the file
    behind (atomic_path). It waits while either is under way, then stops within a few retries."""
    from hybridgran.io.children import RETRY_S, Stopped, stop_signals

    compiled = False
    with pytest.raises(Stopped) as stopped, stop_signals():
        with holder():
            os.kill(os.getpid(), sig)
            time.sleep(10 * RETRY_S)  # the handler runs here, retries, and must not raise
            compiled = True
        released = time.perf_counter()
        time.sleep(1.0)
    assert compiled and stopped.value.signum == sig
    assert time.perf_counter() - released < 0.5  # raised at the first retry after the release


FAKE_ENGINE = """
import subprocess, sys, time
grandchild = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
with open(sys.argv[1], "w") as fh:
    fh.write(f"{__import__('os').getpid()} {grandchild.pid}")
time.sleep(120)
"""

WRAPPER = """
import sys
from hybridgran.engines.base import run_logged
from hybridgran.io.children import stop_signals
with stop_signals():
    run_logged([sys.executable, sys.argv[1], sys.argv[2]], sys.argv[3], "log.lammps")
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_no_engine_process_outlives_hybridgran(tmp_path, sig):
    """An engine (a stand-in that starts a child of its own, as mpirun starts ranks) under run_logged:
    SIGTERM or SIGINT to hybridgran end the engine's process group; a SIGKILL of hybridgran takes the
    engine with it (the kernel's parent-death signal)."""
    engine, pidfile = tmp_path / "engine.py", tmp_path / "pids"
    engine.write_text(textwrap.dedent(FAKE_ENGINE))
    proc = subprocess.Popen(
        [sys.executable, "-c", WRAPPER, str(engine), str(pidfile), str(tmp_path)], env=ENV, stderr=subprocess.PIPE
    )
    end = time.perf_counter() + 60
    while not (pidfile.is_file() and len(pidfile.read_text().split()) == 2) and time.perf_counter() < end:
        time.sleep(0.05)
    engine_pid, grandchild = map(int, pidfile.read_text().split())
    assert alive(engine_pid) and alive(grandchild)
    proc.send_signal(sig)
    proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert gone([engine_pid])
    if sig != signal.SIGKILL:
        assert gone([grandchild])
    elif alive(grandchild):  # a SIGKILL leaves hybridgran no moment to end the group: the engine's own child
        os.kill(grandchild, signal.SIGKILL)  # is the engine's to end (mpirun's proxies end their ranks)


def engine_processes(run_dir):
    """{pid: command name} of the live processes working in ``run_dir`` (orphans under PID 1 included)."""
    from hybridgran.dem.collapse import processes_in

    found = {}
    for pid in processes_in(run_dir):
        try:
            found[pid] = Path(f"/proc/{pid}/comm").read_text().strip()
        except OSError:
            continue
    return {pid: name for pid, name in found.items() if alive(pid)}


def start_crosscheck(out, ranks, stderr):
    """A real LAMMPS cross-check of the quick one-sided bed on ``ranks`` ranks, once its engine runs:
    (the hybridgran process, {pid: name} of the engine's processes: lmp ranks, mpirun and its proxy)."""
    cmd = [sys.executable, "-m", "hybridgran", "crosscheck", "--engine", "lammps", "--scene", "one-sided"]
    proc = subprocess.Popen([*cmd, "--np", str(ranks), "--out", str(out)], env=ENV, stderr=stderr, text=True)
    wanted = sorted(["lmp"] * ranks + (["hydra_pmi_proxy", "mpirun"] if ranks > 1 else []))
    end, engine = time.perf_counter() + 120, {}
    while sorted(engine.values()) != wanted and proc.poll() is None and time.perf_counter() < end:
        time.sleep(0.1)
        engine = engine_processes(out / "dem")
    assert sorted(engine.values()) == wanted
    time.sleep(1.0)  # the engine is settling the bed
    return proc, engine


def none_left(run_dir, within_s=5.0):
    """Whether every process working in ``run_dir`` ends within ``within_s``; any left is killed."""
    end = time.perf_counter() + within_s
    while engine_processes(run_dir) and time.perf_counter() < end:
        time.sleep(0.05)
    left = engine_processes(run_dir)
    for pid in left:  # not to leave them running past the test
        os.kill(pid, signal.SIGKILL)
    return not left


@pytest.mark.lammps
@pytest.mark.parametrize("ranks", [1, 2])
def test_sigterm_to_a_crosscheck_ends_its_lammps(tmp_path, ranks):
    """The real engine: once it runs under hybridgran, SIGTERM leaves no process of it."""
    proc, engine = start_crosscheck(tmp_path, ranks, subprocess.PIPE)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM
    assert (
        err.strip().splitlines()[-1]
        == "hybridgran crosscheck: stopped by SIGTERM; with LAMMPS, --resume continues from its last restart file"
    )
    assert gone(list(engine)) and none_left(tmp_path / "dem")


@pytest.mark.lammps
@pytest.mark.parametrize("ranks", [1, 2])
def test_a_sigkill_of_a_crosscheck_leaves_no_engine_process(tmp_path, ranks):
    """SIGKILL leaves hybridgran no moment to end its engine: the kernel's parent-death signal must reach
    the engine's binary itself (not a launcher in front of it) or mpirun, whose Hydra proxies then end the
    ranks. Every process working in the run's engine folder is gone within a few seconds."""
    proc, engine = start_crosscheck(tmp_path, ranks, subprocess.DEVNULL)
    proc.kill()
    proc.wait(timeout=10)
    assert none_left(tmp_path / "dem"), "an engine process outlived a SIGKILL of hybridgran"


def test_a_finished_run_with_figures_prints_no_traceback(tmp_path):
    """The figure workers are forked with hybridgran's SIGTERM handler; their pool ends them by SIGTERM,
    which must end them as by default, not raise in them."""
    proc = cli(tmp_path / "run", "--set", "output.figures=true")
    _, err = finish(proc)
    assert "Traceback" not in err and (tmp_path / "run" / "packing_maps.png").is_file()


def test_a_stop_wrapped_by_a_c_extension_is_still_a_stop():
    """Numba's dispatcher can turn a stop raised under it into 'SystemError: ... returned a result with
    an exception set', the stop its cause: hybridgran still ends as stopped, any other SystemError not."""
    from hybridgran.cli import _stop_behind
    from hybridgran.io.children import Stopped

    try:
        try:
            raise Stopped(signal.SIGTERM)
        except Stopped as stop:
            raise SystemError("returned a result with an exception set") from stop
    except SystemError as wrapped:
        assert _stop_behind(wrapped).signum == signal.SIGTERM
    assert _stop_behind(SystemError("no stop behind it")) is None
