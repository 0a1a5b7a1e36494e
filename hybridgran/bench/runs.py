"""One benchmark case = one collapse run through the public command line, in its own process, and the
errors of its deposit against a reference run.

Running ``hybridgran collapse`` / ``hybridgran crosscheck`` as a child process (rather than calling the
solver in-process) is deliberate: the numbers measured are the ones a user gets from the documented
front door; a hang or a hard crash of one case cannot take the benchmark down (each case has a
timeout); and the Numba thread count of a case is set by its environment.

Errors of a run against a reference (same scene, other resolution or engine; the deposit
measures of :mod:`hybridgran.column.deposit`):

* ``err_runout_rel = |R - R_ref| / R_ref`` (runout, m),
* ``err_height_rel = |H_f - H_f,ref| / H_f,ref`` (final height, m),
* ``err_angle_deg = |theta - theta_ref|`` (angle of repose, deg),
* ``err_profile_l2``: L2 difference of the final free-surface profiles over the deposit, normalised by
  the initial height H0 (:func:`hybridgran.reporting.html.profile_difference`).

A number that cannot be computed is ``None`` and its reason is given in ``reasons`` (never NaN).
"""

import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridgran.io import children
from hybridgran.io.files import read_csv, read_json, write_json

# the outputs a timing or memory measurement switches off
QUIET_OUTPUT = {"output.vtu": False, "output.figures": False, "sph.checkpoint_every": 0}
ERROR_KEYS = ("err_runout_rel", "err_height_rel", "err_angle_deg", "err_profile_l2")
REPEAT_STUDY = "reference repeat"  # bench rows of the finest run repeated from perturbed starts
# Repeats start from the lattice displaced by up to +-REPEAT_DISORDER/2 spacings (a perturbation far
# below any physical scale): how far they land from the unperturbed run is the spread that round-off
# alone gives the deposit; errors below it are not resolved.
REPEAT_DISORDER = 1e-3
CASE_RECORD = "bench_case.json"  # how a finished case was run: what ``--resume`` compares


@dataclass
class RunResult:
    """What one collapse case gave: the run's summary.json, its last profile and how it ended.

    status: 'ok', 'unstable-diagnosed' (the solver stopped with InstabilityError), 'failed' (any other
    exit or missing output), 'timeout'. message: the last line of stderr when not ok."""

    label: str
    out_dir: Path
    status: str
    wall_time_s: float  # of the child process, launch and JIT loading included
    summary: dict = field(default_factory=dict)
    profile: tuple | None = None  # (x_m (M,), height_m (M,)) at the last output time
    message: str = ""
    returncode: int | None = None
    resumed: bool = False  # read back from an earlier bench's finished case (--resume)

    @property
    def ok(self):
        return self.status == "ok"

    def value(self, key):
        v = self.summary.get(key)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def child_env(threads=None):
    """Environment of a case: quiet progress, and NUMBA_NUM_THREADS when a thread count is given."""
    env = dict(os.environ, HYBRIDGRAN_QUIET="1", OMP_NUM_THREADS="1")
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(int(threads))
    return env


def hybridgran_command(*args):
    """argv that runs ``hybridgran ARGS`` with this interpreter (no reliance on PATH)."""
    return [sys.executable, "-m", "hybridgran.cli", *map(str, args)]


def run_child(argv, out_dir, timeout_s, threads=None, log_name="bench_case.log"):
    """Run argv with a timeout; (returncode or None on timeout, wall s, stderr text). stdout+stderr are
    kept in ``out_dir/log_name``. On timeout the whole process group is killed."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / log_name
    start = time.perf_counter()
    with open(log, "w") as fh:
        proc = children.start(argv, stdout=fh, stderr=subprocess.STDOUT, env=child_env(threads), text=True)
        with children.owned(proc):  # a bench stopped by Ctrl-C or SIGTERM leaves no case running
            rc = _wait_or_kill(proc, timeout_s)
    wall = time.perf_counter() - start
    return rc, wall, log.read_text(errors="replace")


def _wait_or_kill(proc, timeout_s):
    """Exit code of proc, or None when it ran past timeout_s and its process group was killed. A blocking
    wait returns the moment the child exits (``Popen.wait(timeout)`` polls, up to 50 ms late: 5 % of a
    one-second case); a timer kills the group at the timeout."""
    import signal
    import threading

    expired = threading.Event()

    def kill_group():
        expired.set()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            proc.kill()

    timer = threading.Timer(timeout_s, kill_group)
    timer.daemon = True
    timer.start()
    try:
        rc = proc.wait()
    finally:
        timer.cancel()
    return None if expired.is_set() else rc


def _last_error_line(text):
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    for line in reversed(lines):
        if "Error" in line or "error" in line:
            return line[:500]
    return lines[-1][:500] if lines else ""


def settings_args(settings):
    """``--set key=value`` arguments from a {key: value} dict (TOML literals for the values)."""
    out = []
    for key, value in settings.items():
        out += ["--set", f"{key}={toml_literal(value)}"]
    return out


def toml_literal(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def run_collapse_case(
    label, scene, settings, out_dir, *, engine="sph", law=None, timeout_s=600, threads=None, extra_args=(), resume=False
):
    """Run one collapse (``hybridgran collapse`` for engine 'sph', ``hybridgran crosscheck --engine E``
    otherwise) with ``--set`` settings into ``out_dir``; return a :class:`RunResult`.

    Each finished case leaves ``out_dir/bench_case.json`` (its command line, exit code and wall time).
    ``resume``: a case whose record holds the same command line and a clean exit is not run again; its
    result is read back from its outputs with the recorded wall time (a long study stopped part-way
    goes on where it stopped)."""
    out_dir = Path(out_dir)
    if engine == "sph":
        argv = hybridgran_command(
            "collapse", "--scene", scene, *settings_args(settings), "--out", out_dir, "--overwrite"
        )
        if law is not None:
            argv += ["--law", str(law)]
    else:
        # preset 'full' keeps the scene's size (the quick preset halves it); the settings set the grains
        argv = hybridgran_command(
            "crosscheck",
            "--engine",
            engine,
            "--scene",
            scene,
            "--preset",
            "full",
            *settings_args(settings),
            "--out",
            out_dir,
            "--overwrite",
        )
    argv += list(extra_args)
    command = [str(a) for a in argv[1:]] + [f"threads={threads}"]  # not the interpreter's path
    done = finished_case(out_dir, command) if resume else None
    if done is not None:
        log = out_dir / "bench_case.log"
        text = log.read_text(errors="replace") if log.is_file() else ""
        result = collect_result(label, out_dir, done["returncode"], done["wall_time_s"], text)
        result.resumed = True
        return result
    rc, wall, text = run_child(argv, out_dir, timeout_s, threads=threads)
    record_case(out_dir, command, rc, wall)
    return collect_result(label, out_dir, rc, wall, text)


def record_case(out_dir, command, returncode, wall_time_s):
    """Write ``out_dir/bench_case.json``: what :func:`finished_case` compares on ``--resume``."""
    write_json(Path(out_dir) / CASE_RECORD, {"command": command, "returncode": returncode, "wall_time_s": wall_time_s})


def finished_case(out_dir, command):
    """The record of a case in ``out_dir`` run with ``command`` that exited cleanly, else None."""
    path = Path(out_dir) / CASE_RECORD
    if not path.is_file():
        return None
    try:
        record = read_json(path)
    except ValueError:
        return None
    if record.get("command") != command or record.get("returncode") != 0:
        return None
    return record


def collect_result(label, out_dir, rc, wall, text):
    """Classify a finished case from its exit code, its stderr and its output files."""
    out_dir = Path(out_dir)
    if rc is None:
        return RunResult(label, out_dir, "timeout", wall, message="no result within the timeout (hang?)")
    if rc != 0:
        status = "unstable-diagnosed" if "InstabilityError" in text else "failed"
        return RunResult(label, out_dir, status, wall, message=_last_error_line(text), returncode=rc)
    summary_path = out_dir / "summary.json"
    if not summary_path.is_file():
        return RunResult(label, out_dir, "failed", wall, message="exit 0 but no summary.json", returncode=rc)
    try:
        summary = read_json(summary_path)
    except ValueError as exc:
        return RunResult(label, out_dir, "failed", wall, message=f"summary.json unreadable: {exc}", returncode=rc)
    profile, why = last_profile(out_dir / "profiles.csv")
    result = RunResult(label, out_dir, "ok", wall, summary=summary, profile=profile, returncode=rc)
    if why:
        result.message = why
    return result


def last_profile(path):
    """(x_m, height_m) of the last output time in a profiles.csv, and '' or the reason it is missing."""
    path = Path(path)
    if not path.is_file():
        return None, f"{path.name} missing"
    cols = read_csv(path)
    for name in ("time_s", "x_m", "height_m"):
        if name not in cols:
            return None, f"{path.name} has no column {name!r}"
    t = np.asarray(cols["time_s"], float)
    if t.size == 0:
        return None, f"{path.name} is empty"
    last = t == t.max()
    x, h = np.asarray(cols["x_m"], float)[last], np.asarray(cols["height_m"], float)[last]
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(h))):
        return None, f"{path.name}: non-finite values at the last time"
    order = np.argsort(x)
    return (x[order], h[order]), ""


def non_finite_outputs(out_dir):
    """Names of output tables in ``out_dir`` that hold NaN/inf (a silent blow-up), else []."""
    bad = []
    for path in sorted(Path(out_dir).glob("*.csv")):
        if path.name.startswith("bench_"):
            continue
        cols = read_csv(path)
        for name, values in cols.items():
            if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
                bad.append(f"{path.name}:{name}")
                break
            if values.dtype.kind in "US" and np.any(np.isin(np.char.lower(values.astype(str)), ("nan", "inf", "-inf"))):
                bad.append(f"{path.name}:{name}")
                break
    return bad


def profile_l2(x, h, x_ref, h_ref, h0):
    """L2 profile difference normalised by H0 through the report's definition (one definition for the
    report and the benchmark). None and a reason when hybridgran.reporting.html does not provide it yet."""
    try:
        from hybridgran.reporting.compare import profile_difference
    except ImportError as exc:
        return None, f"hybridgran.reporting.html.profile_difference unavailable ({exc})"
    value = profile_difference(np.asarray(x), np.asarray(h), np.asarray(x_ref), np.asarray(h_ref), h0)
    value = float(value)
    return (value, "") if math.isfinite(value) else (None, "profile difference is not finite")


def perturbed(settings, seed):
    """``settings`` with the start perturbed by REPEAT_DISORDER spacings, drawn with ``seed``."""
    return {**settings, "sph.initial_disorder": REPEAT_DISORDER, "sph.seed": seed}


def largest_errors(errors):
    """Per measure, the largest of a list of error dicts (deposit_errors' first item); None for a
    measure that any of them lacks (a run failed) or for an empty list: the round-off spread."""
    return {
        k: max(e[k] for e in errors) if errors and all(e.get(k) is not None for e in errors) else None
        for k in ERROR_KEYS
    }


def deposit_errors(run, ref, h0=None, suffix=""):
    """The four error measures of ``run`` against ``ref`` (two :class:`RunResult`); keys get ``suffix``.

    Returns (errors {key: float or None}, reasons {key: str})."""
    errors, reasons = {}, {}

    def put(key, value, why=""):
        errors[key + suffix] = value
        if value is None:
            reasons[key + suffix] = why or "not computable"

    if not run.ok or not ref.ok:
        why = f"run {run.label}: {run.status}" if not run.ok else f"reference {ref.label}: {ref.status}"
        for key in ERROR_KEYS:
            put(key, None, why)
        return errors, reasons
    for key, name, rel in (
        ("err_runout_rel", "runout_m", True),
        ("err_height_rel", "final_height_m", True),
        ("err_angle_deg", "angle_of_repose_deg", False),
    ):
        a, b = run.value(name), ref.value(name)
        if a is None or b is None:
            put(key, None, f"{name} missing or null in {'run' if a is None else 'reference'} summary")
        elif rel and b == 0:
            put(key, None, f"reference {name} is 0")
        else:
            put(key, abs(a - b) / abs(b) if rel else abs(a - b))
    h0 = h0 if h0 is not None else ref.value("initial_height_m") or run.value("initial_height_m")
    if run.profile is None or ref.profile is None:
        put("err_profile_l2", None, run.message or ref.message or "profile missing")
    elif not h0:
        put("err_profile_l2", None, "initial_height_m missing")
    else:
        value, why = profile_l2(*run.profile, *ref.profile, h0)
        put("err_profile_l2", value, why)
    return errors, reasons


def observed_order(resolutions, errors):
    """Least-squares slope p of log(err) against log(resolution) (err ~ C dx^p), over points with a
    positive finite error. Returns (p, n_points, reason); p is None with a reason if < 2 points."""
    pts = [
        (math.log(r), math.log(e))
        for r, e in zip(resolutions, errors)
        if e is not None and r and e > 0 and math.isfinite(e)
    ]
    if len(pts) < 2:
        return None, len(pts), "fewer than two resolutions with a non-zero error against the reference"
    x, y = np.array(pts).T
    if np.ptp(x) == 0:
        return None, len(pts), "all resolutions equal"
    p = float(np.polyfit(x, y, 1)[0])
    return p, len(pts), ""
