"""The peer measured side by side: PySPH 1.0b2 (PyPI) on its 2-D dam break.

PySPH is not a dependency of hybridgran. The bench looks for it in this interpreter, then in the
interpreter named by ``$HYBRIDGRAN_PYSPH_PYTHON`` (``workflows/bench.py --install-pysph`` makes such a
virtual environment with ``pip install pysph==1.0b2``). When neither has it, or it fails to build or
run, the result is ``pysph: unavailable (reason)``, not a failure of the bench.

The case is PySPH's 2-D dam break (a 1 x 2 m water column in a 4 x 4 m tank, WCSPH, Wendland quintic
kernel, hdx = 1.3) built in :mod:`hybridgran.bench.peer_case` with h and m set from dx (h = hdx dx,
m = rho0 dx^2): the shipped example fixes h and ignores ``--dx``, and diverges at fine dx. It runs
serially (OMP_NUM_THREADS=1, no ``--openmp``). ``app.setup`` generates and compiles the Cython (or
loads it from ``~/.pysph``) and a few warm-up steps follow; the timed steps continue the same
solver, and are timed from the end of the first timed step to the end of the last (a post-step
callback), so neither the compile, nor ``solve()``'s initial acceleration evaluation and output, are
in the time.

Pair interactions per step are counted as for our solver (:func:`hybridgran.bench.throughput.pairs_in_support`):
pairs of a fluid (moving) particle with any other particle, fluid or boundary, closer than the
kernel support 2h (strictly), on the state at the end of the timed steps, counted once per step
whatever the number of passes the scheme makes (PySPH's EPEC integrator evaluates twice a step; the
boundary particles' own continuity loop is not counted, as our wall dummies' loops are not).
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

PYSPH_VERSION = "1.0b2"

CASE = Path(__file__).with_name("peer_case.py")  # a script: the PySPH interpreter need not have hybridgran


def find_pysph():
    """(python executable, '') of an interpreter with PySPH, or (None, reason)."""
    candidates = [sys.executable]
    env = os.environ.get("HYBRIDGRAN_PYSPH_PYTHON")
    if env:
        candidates.append(env)
    reasons = []
    for python in candidates:
        if not shutil.which(python) and not Path(python).is_file():
            reasons.append(f"{python}: not found")
            continue
        proc = subprocess.run(
            [python, "-c", "import pysph; print(pysph.__version__)"], capture_output=True, text=True, timeout=120
        )
        if proc.returncode == 0:
            return python, proc.stdout.strip()
        reasons.append(f"{python}: pysph not importable")
    return None, "; ".join(reasons) + (
        " (set HYBRIDGRAN_PYSPH_PYTHON, or run workflows/bench.py --install-pysph)" if not env else ""
    )


def install_pysph(venv_dir):
    """A virtual environment with pysph==1.0b2; its python, or raises. pip builds the sdist in an
    isolated build environment (its pyproject pulls the newest Cython, cyarray, compyle: ~6 min on
    2 busy cores, tested with Cython 3.3 there); the runtime Cython, which compiles each case's
    generated code on its first run, is pinned below 3.1, the tested one."""
    venv_dir = Path(venv_dir)
    python = venv_dir / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv_dir)], check=True)
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "numpy", "scipy", "cython<3.1", "mako", "setuptools"], check=True
    )
    subprocess.run([str(python), "-m", "pip", "install", f"pysph=={PYSPH_VERSION}"], check=True)
    return python


def pysph_dam_break(work_dir, quick=True, timeout_s=900):
    """Run the peer case; a dict with status 'ok' and the throughput, or 'unavailable' and the reason."""
    python, version = find_pysph()
    if python is None:
        return {"status": "unavailable", "reason": f"pysph: unavailable ({version})"}
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    script = work_dir / "pysph_dam_break.py"
    shutil.copy(CASE, script)  # the case beside its outputs, as it ran
    dx, steps = (0.02, 200) if quick else (0.02, 1000)  # 5,000 fluid particles: our paper scene has 3,120
    env = dict(os.environ, OMP_NUM_THREADS="1")
    try:
        proc = subprocess.run(
            [python, str(script), str(dx), str(steps), str(work_dir)],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            cwd=work_dir,
            env=env,
        )
    except subprocess.TimeoutExpired:
        return {"status": "unavailable", "reason": f"pysph: unavailable (timeout after {timeout_s} s)"}
    (work_dir / "pysph.log").write_text(proc.stdout + "\n" + proc.stderr)
    for line in proc.stdout.splitlines():
        if line.startswith("BENCH-RESULT "):
            out = json.loads(line[len("BENCH-RESULT ") :])
            out.update(
                status="ok",
                version=version,
                python=python,
                threads=1,
                case="2-D dam break, WCSPH, Wendland quintic, h and m from dx",
            )
            return out
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    return {"status": "unavailable", "reason": f"pysph: unavailable (run failed: {tail[0][:300]})"}
