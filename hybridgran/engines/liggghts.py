"""LIGGGHTS 3.8 through Debian's ``liggghts`` executable (OpenMPI build), fed a deck from
``lammps_inputs/`` with ``-var`` substitutions, optionally under ``/usr/bin/mpirun`` (OpenMPI; never
the LAMMPS wheel's mpich launcher).

Contact-model mapping: ``lammps_inputs/granular_model.in``, the contact model of every LAMMPS deck
(shear cell and collapse), -> ``lammps_inputs/granular_model.liggghts.in``, included by
``collapse.liggghts.in`` (same materials file, same E, nu, rho, mu, mu_wall, mu_roll; * marks an
effective pair value, m* = m_i m_j/(m_i+m_j), R* = R_i R_j/(R_i+R_j), a = sqrt(R* delta)):

=====================  ===========================================  =========================================
quantity               LAMMPS pair/fix granular                      LIGGGHTS gran / wall/gran
=====================  ===========================================  =========================================
normal elastic         hertz/material: 4/3 E* a delta,               model hertz: 4/3 Y* a delta, Y* the same
                       E* = E/(2(1-nu^2)) (walls too)                (walls are atom type 2 with the grains' E)
normal damping         damping coeff_restitution with e:             coefficientRestitution e (same law)
                       2 sqrt(5/6) |beta| sqrt(m* 2 E* a),
                       beta = ln e/sqrt(ln^2 e + pi^2)
tangential elastic     mindlin NULL: 8 G* a, G* = E/(4(2-nu)(1+nu))  tangential history: 8 G* a (same)
tangential damping     x_gamma_t = sqrt(2(1-nu)/(2-nu)) (0.926)      sqrt(S_t/S_n) times the normal one (same)
Coulomb limit          mu |F_n| (mu_wall on walls)                   coefficientFriction (same, type pairs)
rolling                sds: spring kR = 8 G* sqrt(R* delta_ref)      epsd2: spring k_t R*^2 (current overlap),
                       (delta_ref: Hertz overlap under the deck's    no dashpot, limit mu_r |F_n| R*; cdt
                       reference force Fref), no dashpot, limit       (a constant torque mu_r F_n R* against the
                       mu_r |F_n| R_eff                               rolling velocity, no spring) on request
twisting               marshall (from the tangential model)          torsionTorque on: the rolling model's
                                                                     spring/limit also acts on twisting
=====================  ===========================================  =========================================

So the engines share the elastic, damping and friction laws exactly; they differ in the rolling
spring (constant vs overlap-dependent, equal limits) and in the twisting resistance.
``tests/test_contact_model.py`` runs both engines on analytic one-sphere problems through these two
files: the restitution of a normal impact, the 5/7 v0 of a sphere launched sliding, and the
deceleration of a rolling sphere under the limit rolling torque.

LIGGGHTS 3.8 has no ``fix halt`` or ``fix balance``: the deck checks the settled / at-rest criteria
in chunks and keeps a static decomposition, and its random-number seeds must be distinct primes
above 10000 (:func:`prime_seeds`).
"""

import os
import shutil
import subprocess
import tempfile
from functools import cache
from pathlib import Path

from hybridgran.engines.base import Engine
from hybridgran.errors import EngineError

LIGGGHTS_ENV = "HYBRIDGRAN_LIGGGHTS"  # path of another liggghts executable
OPENMPI_MPIRUN = "/usr/bin/mpirun"  # Debian's OpenMPI launcher, which liggghts is built with


class Liggghts(Engine):
    name, label, deck_name, log_name = "liggghts", "LIGGGHTS", "collapse.liggghts.in", "log.liggghts"
    contact_model = "granular_model.liggghts.in"  # the mapping of granular_model.in
    missing = (
        "LIGGGHTS executable 'liggghts' not found (looked at $HYBRIDGRAN_LIGGGHTS, PATH and "
        "/usr/bin/liggghts): install it with 'apt-get install liggghts' or set HYBRIDGRAN_LIGGGHTS"
    )

    def executable(self):
        """$HYBRIDGRAN_LIGGGHTS, then ``liggghts`` on PATH, then /usr/bin/liggghts (None if none is)."""
        candidates = [os.environ.get(LIGGGHTS_ENV), shutil.which("liggghts"), "/usr/bin/liggghts"]
        for path in candidates:
            if path and Path(path).is_file() and os.access(path, os.X_OK):
                return str(path)
        return None

    def version(self):
        """The version banner LIGGGHTS prints (e.g. 'LIGGGHTS-PUBLIC 3.8.0'), or None if absent."""
        exe = self.executable()
        return None if exe is None else _banner_version(exe)

    def launcher(self, ranks, hostfile=None):
        if not Path(OPENMPI_MPIRUN).is_file():
            raise EngineError(
                f"{OPENMPI_MPIRUN} (OpenMPI, which liggghts is built with) not found: "
                "apt-get install openmpi-bin, or run with --np 1"
            )
        hosts = ["--hostfile", hostfile] if hostfile else []  # OpenMPI: 'host slots=N' a line
        return [OPENMPI_MPIRUN, "--allow-run-as-root", "--oversubscribe", *hosts, "-np", str(ranks)]

    def screen(self, workdir):
        return Path(workdir) / "screen.liggghts"  # long contact-model notices


ENGINE = Liggghts()


@cache
def _banner_version(exe):
    with tempfile.TemporaryDirectory() as tmp:
        deck = Path(tmp) / "empty.in"
        deck.write_text("\n")
        try:
            out = subprocess.run(
                [exe, "-in", str(deck), "-log", "none"],
                cwd=tmp,
                capture_output=True,
                text=True,
                timeout=60,
                check=False,
            ).stdout
        except (OSError, subprocess.TimeoutExpired):
            return None
    for line in out.splitlines():
        if "Version" in line:
            return line.split("Version", 1)[1].split(",")[0].strip(" (")
    return None


def _is_prime(n):
    if n < 2:
        return False
    if n % 2 == 0:
        return n == 2
    k = 3
    while k * k <= n:
        if n % k == 0:
            return False
        k += 2
    return True


def prime_seeds(seed, n):
    """``n`` distinct primes above 10000 derived from ``seed`` (LIGGGHTS rejects other seeds)."""
    out = []
    candidate = 10007 + 7919 * (abs(int(seed)) % 100000)
    while len(out) < n:
        if _is_prime(candidate):
            out.append(candidate)
            candidate += 1000
        candidate += 1
    return out
