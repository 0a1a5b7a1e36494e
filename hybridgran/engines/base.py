"""What every engine shares: the command line ``exe -in deck -log log -var k v ...`` (under the
engine's own mpirun for several ranks or a host file) and the environment it runs in, the run that
follows the log's thermo steps, and the deck's ERROR line when it fails."""

import os
import re
import subprocess
import time
from pathlib import Path

from hybridgran.errors import EngineError
from hybridgran.io import children


class Engine:
    """An engine executable fed a deck with ``-var`` substitutions. Subclasses set the names and say
    where the executable and the MPI launcher are."""

    name = ""  # as in hybridgran.engines.ENGINES
    label = ""  # as in messages
    deck_name = ""  # the collapse deck, in hybridgran.engines.DECK_DIR
    contact_model = ""  # the contact-model file the engine's decks include, in DECK_DIR
    log_name = ""  # the log the engine writes in the run directory
    options = ()  # further command-line options
    missing = ""  # the EngineError message when the engine is not installed

    def executable(self):
        """Path of the executable, or None."""
        raise NotImplementedError

    def available(self):
        return self.executable() is not None

    def version(self):
        """The engine's version string, or None."""

    def launcher(self, ranks, hostfile=None):
        """The MPI launcher's command-line prefix for ``ranks`` processes, placed on the hosts that
        ``hostfile`` lists (the launcher's own host-file format) when one is given."""
        raise NotImplementedError

    def environment(self):
        """The environment the engine's processes run in: hybridgran's, with one OpenMP thread a rank
        (the decks are parallel by MPI ranks). Every place that starts the engine uses it."""
        return dict(os.environ, OMP_NUM_THREADS="1")

    def screen(self, workdir):
        """File the engine's screen output goes to (None: discarded)."""

    def require(self):
        """Path of the executable; EngineError with the install hint if the engine is missing."""
        if not self.available():
            raise EngineError(self.missing)
        return self.executable()

    def command(self, deck, variables, *, ranks=1, hostfile=None):
        """``exe -in deck -log log_name [options] -var k v ...``, under the launcher when ``ranks > 1``
        or a ``hostfile`` is given."""
        cmd = [self.require(), "-in", str(Path(deck).resolve()), "-log", self.log_name, *self.options]
        for key, value in variables.items():
            cmd += ["-var", key, str(value)]
        if ranks > 1 or hostfile:
            hostfile = None if hostfile is None else str(Path(hostfile).resolve())
            return [*self.launcher(int(ranks), hostfile), *cmd]
        return cmd

    def run(self, deck, variables, workdir, *, ranks=1, hostfile=None, progress=None):
        """Run ``deck`` with ``variables`` in ``workdir`` (``ranks`` MPI processes, on the hosts of
        ``hostfile`` when given). ``progress(step)`` is called as thermo lines appear in the log.
        Returns the wall time in s. A missing engine or a failed run raises :class:`EngineError` (a
        failed run names the deck's ERROR line: lost atoms, bad input, ...)."""
        cmd = self.command(deck, variables, ranks=ranks, hostfile=hostfile)
        workdir = Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        log = workdir / self.log_name
        env, screen = self.environment(), self.screen(workdir)
        returncode, stderr, wall = run_logged(cmd, workdir, log, progress, screen=screen, env=env)
        if returncode != 0:
            raise EngineError(f"{self.label} failed in {workdir} (exit {returncode}): {deck_error(log, stderr)}")
        return wall


def run_logged(cmd, workdir, log, progress=None, screen=None, env=None):
    """Run an engine command in ``workdir`` (in ``env``, default hybridgran's environment), calling
    ``progress(step)`` from its log's thermo lines.

    Screen output goes to the file ``screen`` (or is discarded). Returns (exit code, stderr, wall s).
    Any exception here (one raised by ``progress``, Ctrl-C, SIGTERM) ends the engine's whole process
    group (:mod:`hybridgran.io.children`) and propagates; the engine also dies with hybridgran.
    """
    start = time.perf_counter()
    with open(screen or os.devnull, "w") as out:
        proc = children.start(cmd, cwd=workdir, env=env, stdout=out, stderr=subprocess.PIPE, text=True)
        with children.owned(proc):
            while True:
                try:
                    proc.wait(timeout=0.5)  # returns as soon as the engine exits
                    break
                except subprocess.TimeoutExpired:
                    pass
                if progress is not None:
                    step = last_thermo_step(log)
                    if step is not None:
                        progress(step)
        wall = time.perf_counter() - start
        stderr = proc.stderr.read()
    return proc.returncode, stderr, wall


_STEP_LINE = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]")


def last_thermo_step(log):
    """The last thermo step number written to a LAMMPS/LIGGGHTS log (None if none yet)."""
    try:
        with open(log, "rb") as fh:
            fh.seek(max(0, os.path.getsize(log) - 4096))
            tail = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(tail):
        match = _STEP_LINE.match(line)
        if match:
            return int(match.group(1))
    return None


def deck_error(log, stderr=""):
    """The first ERROR line of the log or stderr, else their last lines."""
    text = ""
    try:
        text = Path(log).read_text(errors="replace")
    except OSError:
        pass
    for line in (text + "\n" + (stderr or "")).splitlines():
        if line.startswith("ERROR"):
            return line.strip()
    tail = (stderr or text).strip().splitlines()[-3:]
    return " | ".join(tail) or "no ERROR line; see the log"
